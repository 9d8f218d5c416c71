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

Not for kernels that a real-time tick may call first, unless they are marked `live=True`:
loading from the cache inside a tick takes milliseconds of it, so a live session calls
`load_live()` before its paced loop starts, which compiles or loads every kernel so
marked. On a first run a second process compiles some of these kernels while this one
compiles the others (sprayarm._parallel_compile): `load(module, name)` is how it asks for
them, and BEFORE_COMPILE is where this process waits for them.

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

#: called with (module, name) of such a kernel before it compiles or loads in this
#: process (sprayarm._parallel_compile waits there for a second process that compiles it)
BEFORE_COMPILE: list[Callable[[str, str], None]] = []
# module -> name -> (compile or load it, live): the kernels of njit_on_first_call
_DECLARED: dict[str, dict[str, tuple[Callable[[], None], bool]]] = {}


def njit_on_first_call(signature: Any, *, live: bool = False, **options: Any) -> Callable[[Any], Any]:
    """`nb.njit(signature, cache=True, **options)`, compiled at the first call (or by
    `load`). live: a live session may call it, so `load_live` compiles or loads it
    before the session's paced loop."""

    def decorate(function: Any) -> Any:
        dispatcher = nb.njit(cache=True, **options)(function)
        module, name = function.__module__, function.__name__

        def declared() -> None:
            with global_compiler_lock:  # Numba's own (reentrant): a kernel's typing may get here
                if dispatcher.signatures:
                    return
                for hook in tuple(BEFORE_COMPILE):
                    hook(module, name)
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
        _DECLARED.setdefault(module, {})[name] = (declared, live)
        return dispatcher

    return decorate


def load(module: str, name: str | None = None) -> list[str]:
    """Compile (or load from the cache) the kernel `name` of `module` (imported) made by
    njit_on_first_call, or with name None every one of them marked live; returns the
    names."""
    kernels = _DECLARED.get(module, {})
    if name is not None and name not in kernels:
        raise KeyError(f"{module} has no kernel {name!r} of njit_on_first_call (it has {sorted(kernels)})")
    names = [name] if name is not None else [n for n, (_, live) in kernels.items() if live]
    for each in names:
        kernels[each][0]()
    return names


def load_live() -> None:
    """Compile or load every kernel marked live of the modules imported so far: called
    before a paced loop, so that none compiles or loads inside one of its ticks."""
    for module in list(_DECLARED):
        load(module)


#: njit options: no reference counting (module docstring; Numba's private `_nrt`)
UNCOUNTED: dict[str, Any] = {"_nrt": False}
