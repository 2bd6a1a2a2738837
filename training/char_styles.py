"""Style profiles in the character's own body parts: the implementation is
:mod:`motions_runtime.char_styles` (numpy only; stage 2's training targets and the runtime's
matching engine both apply it). This name is that very module (one module object, so every
name, private ones included, is the runtime's)."""

import sys

from motions_runtime import char_styles as _char_styles

sys.modules[__name__] = _char_styles
