"""The numba decorators of the simulation's kernels (issue 17: cold compile time).

`kernel` is njit(cache=True) without the C-callback wrapper numba otherwise compiles for every
dispatcher (a cfunc, for passing the kernel as a first-class function value, which nothing here
does): about 0.4 s less LLVM work over the simulation's kernels, the same machine code.

`internal` is `kernel` without the CPython entry wrapper as well, for the kernels that only other
kernels call: the entry wrapper unboxes every argument (ModelData's 36 arrays included), which cost
~0.5 s of cold compilation per kernel.  The kernel itself is unchanged and is called natively (LLVM
inlines the small ones).  Such a kernel cannot be called from Python (numba has no entry point for
it: the process would crash), so every such kernel has a private _name: call the public kernel
that uses it.
"""

from numba import njit

kernel = njit(cache=True, no_cfunc_wrapper=True)
internal = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
