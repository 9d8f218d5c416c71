"""Options of the compiled kernels shared by several packages.

`UNCOUNTED` compiles a kernel without Numba's reference counting (its private option
`_nrt=False`). Numba counts the references of every array a compiled function receives
(each array of a tuple argument too) on the way in and out of each call, and of every
array it takes out of a tuple; for a kernel called once a tick with tuples of many
arrays that counting is most of the call. Only for kernels that allocate nothing (Numba
refuses to compile an allocation without it) and whose caller holds every array for the
call, as the fast loop's do. The arithmetic is the same: results do not change.
"""

from __future__ import annotations

from typing import Any

UNCOUNTED: dict[str, Any] = {"_nrt": False}
