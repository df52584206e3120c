"""The numba decorator of the kernels that only other kernels call (issue 17: cold compile time).

`internal` is njit(cache=True) without the CPython entry wrapper and the C-callback wrapper that numba
otherwise compiles for every dispatcher: the entry wrapper unboxes every argument (ModelData's 36
arrays included), which cost ~0.5 s of cold compilation per kernel.  The kernel itself is unchanged
and is called natively (LLVM inlines the small ones).  Such a kernel cannot be called from Python
(numba has no entry point for it: the process would crash), so every such kernel has a private
_name: call the public kernel that uses it.
"""

from numba import njit

internal = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
