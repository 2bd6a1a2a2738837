"""Character bundles and the shared encoders directory: manifests and integrity (DESIGN §8).

Torch-free (numpy + the standard library). The exporter (``motions_export.bundle``) writes
what this module reads; the contract is the key list :data:`BUNDLE_KEYS` below, and the
character's part of it is one :class:`motions_runtime.spec.CharacterSpec` (``Manifest.spec``).

A bundle directory holds ``manifest.json`` plus the files it lists under ``"files"``
(relative path -> sha256 hex). :func:`verify_bundle` checks the format version, the kind,
that every listed file exists with its sha256, and that no ``.onnx`` file lies in the
directory without being listed (an unlisted graph is never loaded by accident).

Every problem raises :class:`BundleError` (a :class:`~motions_runtime.errors.FormatError`,
hence a ``MotionsError``) naming the file and the problem, e.g.
``.../denoiser.onnx: sha256 mismatch (manifest 3fa2..., file 91c0...)``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

from motions_runtime.diffusion import SamplerDefaults
from motions_runtime.errors import FormatError
from motions_runtime.paths import ENCODERS_ENV
from motions_runtime.spec import CharacterSpec, SpecError

PathLike = str | os.PathLike

FORMAT_VERSION = 1
BUNDLE_KIND = "motions-character-bundle"
ENCODERS_KIND = "motions-encoders"
MANIFEST_NAME = "manifest.json"
GRAPH_NAMES = ("style_encoder", "canonical_decoder", "denoiser")

#: Every key of a character bundle's manifest.json, in the contract's order.
BUNDLE_KEYS = (
    "format_version", "kind", "name", "character", "skeleton", "fps", "length_unit",
    "feature_layout", "norm", "style_norm", "schedule", "prediction", "sampler_defaults",
    "style_bank", "graphs", "configs", "encoders", "body_parts", "files", "parity",
    "created_by",
)
#: Every key of the encoders directory's manifest.json.
ENCODERS_KEYS = (
    "format_version", "kind", "text", "image", "class_text_embeddings", "conse_k", "files",
    "parity", "created_by",
)


class BundleError(FormatError):
    """A bundle or encoders directory is missing, malformed or tampered with.

    ``BundleError(path, problem)``: ``path`` is the offending file (or directory), or None.
    """


# --------------------------------------------------------------------------- hashing
def sha256_file(path: PathLike, chunk: int = 1 << 20) -> str:
    """The sha256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(chunk), b""):
                h.update(block)
    except OSError as e:
        raise BundleError(path, f"cannot read: {e.strerror or e}") from None
    return h.hexdigest()


def _safe_relpath(root: Path, rel: str, manifest: Path) -> Path:
    """``root / rel`` for a manifest-listed relative path that stays inside ``root``."""
    if not isinstance(rel, str) or not rel or Path(rel).is_absolute() or ".." in Path(rel).parts:
        raise BundleError(manifest, f"files: {rel!r} is not a relative path inside the directory")
    from motions_runtime import limits

    if not limits.path_inside(root, rel):
        raise BundleError(manifest, f"files: {rel!r} is a symbolic link out of the directory")
    return root / rel


def verify_files(directory: PathLike, files: Mapping[str, str]) -> None:
    """Check that every ``files`` entry (relative path -> sha256 hex) exists under
    ``directory`` with that sha256, and that no ``.onnx`` file in ``directory`` (any depth)
    is unlisted. Raises :class:`BundleError` naming the file: "missing", "sha256 mismatch"
    or "not listed in manifest.json"."""
    root = Path(directory)
    manifest = root / MANIFEST_NAME
    if not isinstance(files, Mapping):
        raise BundleError(manifest, f"files must be an object of path -> sha256, got {type(files).__name__}")
    for rel, digest in files.items():
        p = _safe_relpath(root, rel, manifest)
        if not isinstance(digest, str) or len(digest) != 64:
            raise BundleError(manifest, f"files: {rel!r} has no sha256 hex digest (got {digest!r})")
        if not p.is_file():
            raise BundleError(p, "missing (listed in manifest.json)")
        actual = sha256_file(p)
        if actual != digest.lower():
            raise BundleError(p, f"sha256 mismatch (manifest {digest[:12]}..., file {actual[:12]}...)")
    listed = {Path(rel).as_posix() for rel in files}
    for p in sorted(root.rglob("*.onnx")):
        if p.relative_to(root).as_posix() not in listed:
            raise BundleError(p, "not listed in manifest.json (unlisted graphs are refused)")


def _read_json(path: Path) -> dict:
    from motions_runtime import limits

    if not path.exists():
        raise BundleError(path, "missing (not a bundle directory?)")
    try:
        text = limits.read_text(path, what="manifest")
        d = limits.parse_json(path, text, "manifest")
    except BundleError:
        raise
    except FormatError as e:
        raise BundleError(path, e.problem) from None
    if not isinstance(d, dict):
        raise BundleError(path, f"must hold a JSON object, got {type(d).__name__}")
    return d


def _check_header(path: Path, d: dict, kind: str, keys: Iterable[str]) -> None:
    missing = [k for k in keys if k not in d]
    if missing:
        raise BundleError(path, f"missing keys {missing}")
    if d["format_version"] != FORMAT_VERSION:
        raise BundleError(path, f"unsupported format_version {d['format_version']!r} (this runtime reads {FORMAT_VERSION})")
    if d["kind"] != kind:
        raise BundleError(path, f"kind must be {kind!r}, got {d['kind']!r}")


_BUNDLE_DICTS = ("character", "skeleton", "feature_layout", "norm", "style_norm", "schedule", "sampler_defaults",
                 "style_bank", "graphs", "configs", "encoders", "body_parts", "files", "parity")


def _check_types(path: Path, d: dict, dict_keys: Iterable[str]) -> None:
    for k in dict_keys:
        if not isinstance(d[k], dict):
            raise BundleError(path, f"{k} must be a JSON object, got {type(d[k]).__name__}")


# --------------------------------------------------------------------------- schema
#: manifest numbers beyond this are refused (they overflow float32 graphs and numpy products)
MAX_MANIFEST_NUMBER = 1e12


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) <= MAX_MANIFEST_NUMBER


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_sha256(v) -> bool:
    """A sha256 hex digest: 64 hex digits."""
    return isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdefABCDEF" for c in v)


def _num_rows(v, width: int | None) -> bool:
    """A list of finite numbers (``width`` None) or of lists of ``width`` finite numbers."""
    if not isinstance(v, list):
        return False
    if width is None:
        return all(_is_num(x) for x in v)
    return all(isinstance(r, list) and len(r) == width and all(_is_num(x) for x in r) for r in v)


def check_manifest_values(path: Path, d: Mapping[str, Any]) -> None:
    """One check of the types and ranges of every manifest value the runtime reads, so a
    manifest with ``fps: "abc"``, ``schedule.num_steps: "many"``, ``sampler_defaults: {}``
    or ``configs: {}`` is one :class:`BundleError` naming the field, before any of it is
    used. Dimensions are bounded by ``limits.MAX_BUNDLE_DIM`` / ``MAX_JOINTS``. Keys the
    runtime does not read are not checked (newer exporters may add some).

    Long on purpose: it is the manifest's value schema written out once, field by field in
    the manifest's order, with three local helpers; split into sections it would be the
    same lines spread over functions that each need all three helpers."""
    from motions_runtime import limits

    dim = limits.MAX_BUNDLE_DIM

    def need(ok: bool, field: str, want: str, v) -> None:
        if not ok:
            raise BundleError(path, f"{field} must be {want}, got {repr(v)[:60]}")

    def get(sect: str, key: str):
        v = d[sect]
        if key not in v:
            raise BundleError(path, f"{sect}: missing key {key!r}")
        return v[key]

    def pos_int(field: str, v, hi: int = dim, lo: int = 1) -> None:
        need(_is_int(v) and lo <= v <= hi, field, f"an integer in {lo}..{hi}", v)

    for k in ("name", "prediction", "created_by"):
        need(isinstance(d[k], str), k, "a string", d[k])
    need(_is_num(d["fps"]) and 0.1 <= d["fps"] <= 10000, "fps", "a number in 0.1..10000", d["fps"])
    need(_is_num(d["length_unit"]) and d["length_unit"] > 0, "length_unit", "a positive number", d["length_unit"])
    pos_int("character.source_frames", get("character", "source_frames"))
    sk = d["skeleton"]
    names = get("skeleton", "names")
    need(isinstance(names, list) and 1 <= len(names) <= limits.MAX_JOINTS and all(isinstance(n, str) for n in names),
         "skeleton.names", f"a list of 1..{limits.MAX_JOINTS} strings", names)
    j = len(names)
    par = get("skeleton", "parents")
    need(isinstance(par, list) and len(par) == j and all(_is_int(x) for x in par), "skeleton.parents",
         f"a list of {j} integers", par)
    need(_num_rows(get("skeleton", "offsets"), 3) and len(sk["offsets"]) == j, "skeleton.offsets",
         f"{j} rows of 3 numbers", sk["offsets"])
    for k, w in (("rest_rot", 4), ("rest_scale", 3), ("base", 4)):
        if sk.get(k) is not None:
            n = 4 if k == "base" else j
            need(_num_rows(sk[k], w) and len(sk[k]) == n, f"skeleton.{k}", f"{n} rows of {w} numbers", sk[k])
    if "unit" in sk:
        need(_is_num(sk["unit"]) and sk["unit"] > 0, "skeleton.unit", "a positive number", sk["unit"])
    pos_int("feature_layout.num_joints", get("feature_layout", "num_joints"), limits.MAX_JOINTS)
    if "dim" in d["feature_layout"]:
        pos_int("feature_layout.dim", d["feature_layout"]["dim"])
    fl = d["feature_layout"]
    if "root_channels" in fl:
        need(isinstance(fl["root_channels"], list) and all(isinstance(x, str) for x in fl["root_channels"]),
             "feature_layout.root_channels", "a list of strings", fl["root_channels"])
    if "translated" in fl:
        need(isinstance(fl["translated"], list) and all(_is_int(x) for x in fl["translated"]),
             "feature_layout.translated", "a list of joint indices", fl["translated"])
    if "rot_repr" in d["feature_layout"]:
        need(isinstance(d["feature_layout"]["rot_repr"], str), "feature_layout.rot_repr", "a string",
             d["feature_layout"]["rot_repr"])
    for sect in ("norm", "style_norm"):
        mean, std = get(sect, "mean"), get(sect, "std")
        need(_num_rows(mean, None) and 1 <= len(mean) <= dim, f"{sect}.mean", f"a list of 1..{dim} numbers", mean)
        need(_num_rows(std, None) and len(std) == len(mean) and all(x > 0 for x in std), f"{sect}.std",
             f"a list of {len(mean)} positive numbers", std)
    need(isinstance(get("schedule", "kind"), str), "schedule.kind", "a string", d["schedule"]["kind"])
    pos_int("schedule.num_steps", get("schedule", "num_steps"))
    for k, v in d["schedule"].items():
        if k not in ("kind", "num_steps"):
            need(_is_num(v), f"schedule.{k}", "a number", v)
    read_sampler_defaults(path, d)
    need(isinstance(get("style_bank", "file"), str), "style_bank.file", "a string", d["style_bank"]["file"])
    pos_int("style_bank.k", get("style_bank", "k"))
    need(_is_num(get("style_bank", "temperature")) and d["style_bank"]["temperature"] > 0, "style_bank.temperature",
         "a positive number", d["style_bank"]["temperature"])
    for g, spec in d["graphs"].items():
        need(isinstance(spec, dict), f"graphs.{g}", "an object", spec)
        for k in ("file", "inputs", "outputs", "opset", "ir_version"):
            if k not in spec:
                raise BundleError(path, f"graphs.{g}: missing key {k!r}")
        need(isinstance(spec["file"], str), f"graphs.{g}.file", "a string", spec["file"])
        for k in ("inputs", "outputs"):
            v = spec[k]
            need(isinstance(v, list) and all(isinstance(t, dict) and isinstance(t.get("name"), str)
                                             and isinstance(t.get("shape", []), list) for t in v),
                 f"graphs.{g}.{k}", "a list of {name, shape} objects", v)
        for k in ("opset", "ir_version"):
            pos_int(f"graphs.{g}.{k}", spec[k], 1000)
    node, where = d["configs"], "configs"
    for k in ("style_model", "encoder"):  # read by motion prompts only: checked when present
        if k not in node:
            break
        node, where = node[k], f"{where}.{k}"
        need(isinstance(node, dict), where, "an object", node)
    else:
        if "max_len" in node:
            pos_int(f"{where}.max_len", node["max_len"])
    need(_is_sha256(get("encoders", "sha256")), "encoders.sha256", "a sha256 hex digest (the encoders id)",
         d["encoders"]["sha256"])
    pos_int("encoders.text_dim", get("encoders", "text_dim"))
    for rel, digest in d["files"].items():
        if not isinstance(rel, str) or not rel or Path(rel).is_absolute() or ".." in Path(rel).parts or "\\" in rel:
            raise BundleError(path, f"files: {rel!r} is not a relative path inside the directory")
        need(_is_sha256(digest), f"files.{rel}", "a sha256 hex digest", digest)


def read_sampler_defaults(path: Path, d: Mapping[str, Any]) -> SamplerDefaults:
    """The manifest's ``sampler_defaults`` as a :class:`~motions_runtime.diffusion.SamplerDefaults`
    (its strict ``from_dict``; ``steps`` at most the schedule's length); a bad field is a
    :class:`BundleError` naming ``path`` and the field."""
    try:
        return SamplerDefaults.from_dict(d["sampler_defaults"], path, max_steps=d["schedule"]["num_steps"])
    except FormatError as e:
        raise BundleError(path, e.problem) from None


def _manifest_path(path: PathLike) -> Path:
    p = Path(path)
    return p / MANIFEST_NAME if p.is_dir() else p


# --------------------------------------------------------------------------- bundles
@dataclass(frozen=True, eq=False)
class Manifest:
    """A character bundle's parsed ``manifest.json`` (every contract key, as JSON values,
    but ``sampler_defaults``: a :class:`~motions_runtime.diffusion.SamplerDefaults`).

    ``path`` is the bundle directory and ``sha256`` the digest of its manifest.json;
    ``spec`` is the character's :class:`~motions_runtime.spec.CharacterSpec` (skeleton,
    layout, norm stats, schedule, fps, units, prediction, source frames, body parts)
    read from the manifest's keys. The ``build_*`` helpers return its parts (no hidden
    defaults: each reads only what the manifest holds).
    """

    path: Path
    sha256: str
    spec: CharacterSpec
    format_version: int
    kind: str
    name: str
    character: dict
    skeleton: dict
    fps: float
    length_unit: float
    feature_layout: dict
    norm: dict
    style_norm: dict
    schedule: dict
    prediction: str
    sampler_defaults: SamplerDefaults
    style_bank: dict
    graphs: dict
    configs: dict
    encoders: dict
    body_parts: dict
    files: dict
    parity: dict
    created_by: str

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: PathLike = ".", sha256: str = "") -> "Manifest":
        mpath = Path(path) / MANIFEST_NAME
        d = dict(d)
        _check_header(mpath, d, BUNDLE_KIND, BUNDLE_KEYS)
        _check_types(mpath, d, _BUNDLE_DICTS)
        check_manifest_values(mpath, d)
        missing_graphs = [g for g in GRAPH_NAMES if g not in d["graphs"]]
        if missing_graphs:
            raise BundleError(mpath, f"graphs: missing {missing_graphs}")
        for g, spec in d["graphs"].items():
            for k in ("file", "inputs", "outputs", "opset", "ir_version"):
                if k not in spec:
                    raise BundleError(mpath, f"graphs.{g}: missing key {k!r}")
            if spec["file"] not in d["files"]:
                raise BundleError(mpath, f"graphs.{g}: file {spec['file']!r} is not listed in files")
        if d["style_bank"].get("file") not in d["files"]:
            raise BundleError(mpath, f"style_bank: file {d['style_bank'].get('file')!r} is not listed in files")
        try:
            spec = CharacterSpec.from_manifest(d, str(mpath))
        except SpecError as e:
            raise BundleError(mpath, str(e).removeprefix(f"{mpath}: ")) from None
        return cls(path=Path(path), sha256=sha256, spec=spec,
                   **{k: d[k] for k in BUNDLE_KEYS} | {"sampler_defaults": read_sampler_defaults(mpath, d)})

    def to_dict(self) -> dict:
        """The JSON object (contract keys only; ``sampler_defaults`` with every field, a
        legacy manifest's missing ones filled in)."""
        return {k: getattr(self, k) for k in BUNDLE_KEYS} | {"sampler_defaults": self.sampler_defaults.to_dict()}

    def file(self, rel: str) -> Path:
        """Absolute path of a listed file."""
        if rel not in self.files:
            raise BundleError(self.path / MANIFEST_NAME, f"files: {rel!r} is not listed")
        return self.path / rel

    def graph_path(self, graph: str) -> Path:
        """Path of ``"style_encoder"``, ``"canonical_decoder"`` or ``"denoiser"``."""
        if graph not in self.graphs:
            raise BundleError(self.path / MANIFEST_NAME, f"graphs: no {graph!r} (has {sorted(self.graphs)})")
        return self.file(self.graphs[graph]["file"])

    def build_skeleton(self):
        return self.spec.skeleton

    def build_layout(self):
        return self.spec.layout

    def build_norm(self):
        return self.spec.norm

    def build_style_norm(self):
        from motions_runtime.features import NormStats
        return NormStats.from_dict(self.style_norm)

    def build_schedule(self):
        return self.spec.schedule


def load_bundle_manifest(path: PathLike) -> Manifest:
    """Parse a bundle's manifest (``path`` = the bundle directory or its manifest.json);
    checks format_version, kind and that every contract key is present. Does not hash
    the files: see :func:`verify_bundle`."""
    mpath = _manifest_path(path)
    d = _read_json(mpath)
    return Manifest.from_dict(d, mpath.parent, sha256_file(mpath))


def load_manifest(path: PathLike) -> Manifest:
    """Alias of :func:`load_bundle_manifest`."""
    return load_bundle_manifest(path)


def verify_bundle(path: PathLike) -> Manifest:
    """Load a bundle's manifest and verify every file (sha256, no unlisted .onnx).
    Returns the :class:`Manifest`; raises :class:`BundleError`."""
    m = load_bundle_manifest(path)
    verify_files(m.path, m.files)
    return m


# --------------------------------------------------------------------------- encoders
@dataclass(frozen=True, eq=False)
class EncodersManifest:
    """The shared encoders directory's parsed ``manifest.json``.

    ``text``: {"file", "tokenizer", "inputs": ["input_ids", "attention_mask"], "output"};
    ``image``: {"file", "input", "output"}; ``class_text_embeddings``: {"file"};
    ``conse_k``: int; ``files``: relative path -> sha256; ``parity``: measured torch-vs-ORT
    errors; ``sha256``: :func:`encoders_identity` of the manifest (what bundles name in
    ``encoders.sha256``; measured parity errors are left out so rebuilds match).
    """

    path: Path
    sha256: str
    format_version: int
    kind: str
    text: dict
    image: dict
    class_text_embeddings: dict
    conse_k: int
    files: dict
    parity: dict
    created_by: str

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ENCODERS_KEYS}

    @property
    def text_encoder(self) -> Path:
        return self.path / self.text["file"]

    @property
    def tokenizer(self) -> Path:
        return self.path / self.text["tokenizer"]

    @property
    def image_encoder(self) -> Path:
        return self.path / self.image["file"]

    @property
    def class_text_emb(self) -> Path:
        return self.path / self.class_text_embeddings["file"]


def load_encoders_manifest(path: PathLike, verify: bool = True) -> EncodersManifest:
    """Parse (and by default verify every file of) an encoders directory."""
    mpath = _manifest_path(path)
    d = _read_json(mpath)
    _check_header(mpath, d, ENCODERS_KIND, ENCODERS_KEYS)
    _check_types(mpath, d, ("text", "image", "class_text_embeddings", "files", "parity"))
    root = mpath.parent
    refs = [("text", "file"), ("text", "tokenizer"), ("image", "file"), ("class_text_embeddings", "file")]
    for sect, key in refs:
        rel = d[sect].get(key) if isinstance(d[sect], dict) else None
        if rel not in d["files"]:
            raise BundleError(mpath, f"{sect}.{key}: {rel!r} is not listed in files")
    if verify:
        verify_files(root, d["files"])
    return EncodersManifest(path=root, sha256=encoders_identity(d), **{k: d[k] for k in ENCODERS_KEYS})


#: manifest keys that do not identify an encoders build (measured, not built)
_UNIDENTIFYING = ("parity", "created_by")


def encoders_identity(d: Mapping[str, Any]) -> str:
    """The id bundles name an encoders build by: the sha256 of its manifest *without* the
    measured parity errors and the creator line, canonical JSON. Two exports of the same
    encoders (same file sha256s) on different machines get the same id, although their
    measured float errors differ."""
    core = {k: v for k, v in d.items() if k not in _UNIDENTIFYING}
    return hashlib.sha256(json.dumps(core, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def default_encoders_dirs() -> list[Path]:
    """Where encoders are looked for, in order (:func:`motions_runtime.paths.encoders_dirs`):
    ``$MOTIONS_ENCODERS``, the encoders that ship with the package, a source checkout's."""
    from motions_runtime import paths

    return paths.encoders_dirs()


def find_encoders(sha256: str, search_dirs: Iterable[PathLike] | None = None) -> EncodersManifest:
    """The (verified) encoders directory whose manifest.json has digest ``sha256``, among
    ``search_dirs`` (default :func:`default_encoders_dirs`). Raises :class:`BundleError`
    listing what was searched when none matches."""
    dirs = [Path(d) for d in (default_encoders_dirs() if search_dirs is None else search_dirs)]
    found = []
    for d in dirs:
        mpath = _manifest_path(d)
        if not mpath.is_file():
            found.append(f"{d} (no manifest.json)")
            continue
        try:
            digest = encoders_identity(_read_json(mpath))
        except BundleError as e:
            found.append(f"{d} ({e.problem})")
            continue
        if digest == sha256:
            return load_encoders_manifest(mpath, verify=True)
        found.append(f"{d} (encoders id {digest[:12]}...)")
    raise BundleError(None, f"no encoders directory with id {sha256[:12]}... found; searched: "
                      f"{'; '.join(found) or 'nothing'}. The encoders ship with the package (reinstall motions, or "
                      f"re-export the bundle with `motions-export rebank BUNDLE`); or pass --encoders DIR or set "
                      f"${ENCODERS_ENV}")
