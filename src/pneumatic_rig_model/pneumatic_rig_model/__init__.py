"""Physics and control core of the pneumatic servo rig emulator (no ROS imports)."""

import llvmlite.binding

# The compiled kernels call small compiled helpers every integration step (flows, friction,
# the pressure sub-step). numba compiles each helper as a function of its own and leaves the
# inlining to LLVM, whose default budget (225) keeps the larger helpers out of line: a call
# per helper per step, and the flow law not propagated into them as a constant. This budget
# (an LLVM option of this process, set before any kernel compiles; it changes no result)
# inlines them: bench_plant.py 66 -> 36 ns per integration step, all kernels compiled in
# 17.5 s instead of 15 s (numba's own ``inline='always'`` gives such code after 134 s).
llvmlite.binding.set_option('pneumatic_rig_model', '-inline-threshold=1000')
