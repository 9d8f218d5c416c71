"""Options and forms of the compiled kernels shared by several packages.

`njit_on_first_call`: kernels with an explicit signature, compiled at their first call
instead of at import.

`nb.njit(signature, cache=True)` compiles (or loads from the disk cache) when the module
is imported. For an entry point that the commands a new user runs first (`demo`, `run`,
an area run) never call, that is compile time spent on a first run for nothing, and cache
loading spent on every import. `njit_on_first_call(signature, ...)` gives the same
dispatcher with the same single signature, compiled or loaded at the first call (from
Python or from another kernel's typing) and closed to other signatures from then on,
exactly as the eager form: a call with other types fails with the same TypeError, the
cache entry is the same.

Not for kernels that a real-time tick may call first: loading from the cache there takes
milliseconds of the tick.

`UNCOUNTED` compiles a kernel without Numba's reference counting (its private option
`_nrt=False`). Numba counts the references of every array a compiled function receives
(each array of a tuple argument too) on the way in and out of each call, and of every
array it takes out of a tuple; for a kernel called once a tick with tuples of many
arrays that counting is most of the call. Only for kernels that allocate nothing (Numba
refuses to compile an allocation without it) and whose caller holds every array for the
call, as the fast loop's do. The arithmetic is the same: results do not change.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba as nb
from numba.core.compiler_lock import global_compiler_lock


def njit_on_first_call(signature: Any, **options: Any) -> Callable[[Any], Any]:
    """`nb.njit(signature, cache=True, **options)`, compiled at the first call."""

    def decorate(function: Any) -> Any:
        dispatcher = nb.njit(cache=True, **options)(function)

        def declared() -> None:
            with global_compiler_lock:  # Numba's own (reentrant): a kernel's typing may get here
                if dispatcher.signatures:
                    return
                dispatcher.compile(signature)
                dispatcher.disable_compile()
                # both hooks back to the class's: nothing of this module stays in the calls
                del dispatcher._compile_for_args, dispatcher.get_call_template

        def first_call(*args: Any, **kws: Any) -> Any:
            declared()
            return dispatcher  # the caller (Numba's C dispatcher) calls it again: now typed

        def first_typing(args: Any, kws: Any) -> Any:
            declared()
            return dispatcher.get_call_template(args, kws)

        dispatcher._compile_for_args = first_call
        dispatcher.get_call_template = first_typing
        return dispatcher

    return decorate


#: njit options: no reference counting (module docstring; Numba's private `_nrt`)
UNCOUNTED: dict[str, Any] = {"_nrt": False}
