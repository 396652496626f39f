"""Compiled fast paths of the planner's hot loops (``kinorrt/kernels/csrc``, through ctypes),
over plain arrays: the kernels import only `kinorrt.errors` and `kinorrt.steering`; the
objects whose work they do export what the kernels need.

- `build`: the ``KINORRT_KERNELS`` switch, the build of ``csrc/kernels.h`` + ``csrc/*.c`` as
  one unit into the artifact cache, and the load, which checks the library against
- `layout`: the Python declarations of ``kernels.h`` (structs, constants, the count enum,
  function signatures); a library that differs is refused with one warning.
- `edge`: `EdgeKernel` on the `EdgeArrays` of ``EdgeChecker.kernel_params``.
- `cert`: `CertKernel` on the `CertArrays` of ``CertifiedSampling.kernel_params``: the
  certified check of a non-nilpotent model's edge.
- `exact`: `ExactKernel` on the `ExactArrays` of ``ExactCost.kernel_params``.
- `choose`: `ChooseCall` and `RewireCall`, ChooseParent and Rewire in one call each
  (the planner's side is `kinorrt.planners.kernels`).
- `scan`: `within_scan`, NearestIndex's brute-force radius scan.
- `ktable`: `KTableKernel`, the K(t) table search's passes (`kinorrt.steering.ktable`'s
  twin); registered with the steering layer on import.

Without a C compiler, with the model's serialized backend, or with ``KINORRT_KERNELS=0`` the
kernels are unavailable (``None``) and the numpy paths run: same decisions, slower.
"""
from kinorrt.kernels.build import enabled, library
from kinorrt.kernels.cert import CertArrays, CertKernel
from kinorrt.kernels.choose import ChooseCall, Counts, RewireCall
from kinorrt.kernels.edge import EdgeArrays, EdgeKernel
from kinorrt.kernels.exact import ExactArrays, ExactKernel
from kinorrt.kernels.scan import within_scan
from kinorrt.kernels import ktable as _ktable  # noqa: F401  (registers the C table passes)

__all__ = ["CertArrays", "CertKernel", "ChooseCall", "Counts", "EdgeArrays", "EdgeKernel", "ExactArrays", "ExactKernel",
           "RewireCall", "enabled", "library", "within_scan"]
