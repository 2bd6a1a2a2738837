"""Resource limits of the runtime's readers and writers (docs/reliability.md).

Every file the runtime reads may come from a stranger. Each reader checks what a file
*declares* (frame counts, accessor counts, buffer lengths, image sizes, key times) against
these limits and against the bytes the file actually holds **before** it allocates, so that a
tiny hostile file gives one clear ``FormatError`` / ``BundleError`` instead of exhausting
memory. The limits are far above every real asset we know (the largest, the 0 A.D.
infantry GLB, is 32 MB with 247 clips; the longest clip ~3 minutes) and far below what
would take a machine down; a user with a bigger asset can raise them through the
environment variable named beside each (an integer or float), read once at import.

The figures are module constants so that tests and the docs name one number.
"""

from __future__ import annotations

import os


def _env_num(name: str, default, kind=int):
    """``default``, or the value of ``$name`` when it parses as a positive ``kind``."""
    v = os.environ.get(name)
    if v is None:
        return default
    try:
        x = kind(v)
    except ValueError:
        return default
    return x if x > 0 else default


MAX_INPUT_BYTES: int = _env_num("MOTIONS_MAX_INPUT_BYTES", 1 << 30)
"""Largest input file (or external glTF buffer / decompressed ``.pz``) read, bytes (1 GiB)."""

MAX_JOINTS: int = _env_num("MOTIONS_MAX_JOINTS", 4096)
"""Most joints a skeleton may have (0 A.D. rigs have ~100, Mixamo 65, SMPL 24)."""

MAX_FRAMES: int = _env_num("MOTIONS_MAX_FRAMES", 1_000_000)
"""Most frames a read clip may have after resampling (9.3 h at 30 fps)."""

MAX_FRAME_VALUES: int = _env_num("MOTIONS_MAX_FRAME_VALUES", 50_000_000)
"""Most frames x joints of one read or generated clip (an (F, J, 4) float64 array of this
many entries is 1.6 GB; 50 M is 400 MB per float64 copy)."""

MAX_OUTPUT_FRAMES: int = _env_num("MOTIONS_MAX_OUTPUT_FRAMES", 100_000)
"""Most frames ``stylize`` generates per clip (``--frames`` / ``--seconds``): 55 min at
30 fps; the sampler's cost and memory are linear in frames."""

MAX_SECONDS: float = _env_num("MOTIONS_MAX_SECONDS", 86_400.0, float)
"""Largest key time / clip duration read, seconds (one day)."""

MIN_FRAME_TIME: float = 1e-4
"""Smallest frame time accepted (10 kHz); smaller ones (``Frame Time: 1e-300``) are errors."""

MAX_FRAME_TIME: float = 10.0
"""Largest frame time accepted (0.1 Hz)."""

MAX_ACCESSOR_ELEMENTS: int = _env_num("MOTIONS_MAX_ACCESSOR_ELEMENTS", 100_000_000)
"""Most elements of one glTF accessor (count), in any case never more than its bytes allow."""

MAX_IMAGE_PIXELS: int = _env_num("MOTIONS_MAX_IMAGE_PIXELS", 40_000_000)
"""Most pixels of a prompt image or video frame (Pillow's own bomb limit is 89 M and only
warns; 40 M = e.g. 8000 x 5000, 120 MB as RGB)."""

MAX_VIDEO_FRAMES: int = _env_num("MOTIONS_MAX_VIDEO_FRAMES", 100_000)
"""Most frames a prompt video may declare."""

MAX_JSON_DEPTH: int = 64
"""Deepest nesting of a glTF or manifest JSON document (glTF needs ~8)."""

MAX_NAME_CHARS: int = 256
"""Longest animation name / style prompt accepted on the command line, characters."""

MAX_PROMPT_CHARS: int = 2000
"""Longest text prompt, characters (the tokenizer truncates at 256 tokens anyway)."""
