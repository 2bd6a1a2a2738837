"""GenMM, the training-free baseline: the implementation is the runtime's matching engine,
:mod:`motions_runtime.matching` (numpy only). This name is that very module (one module
object, so every name, private ones included, is the runtime's)."""

import sys

from motions_runtime import matching as _matching

sys.modules[__name__] = _matching
