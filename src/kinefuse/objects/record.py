"""A tool named by the user, and what a dataset and a trained model record about it.

A tool is named by a *spec*: a built-in name (`TOOL_NAMES`) or a mesh file (`MESH_SUFFIXES`) with a scale
from the file's units to metres and a symmetry. `resolve_tool(spec, scale, symmetry)` gives the `Tool`
(loaded once per process) after a units check: a mesh whose longest extent, after `scale`, is not that of a
hand-held tool (`PLAUSIBLE_LENGTH_M`) is refused with the scale that would fix it.

`tool_record(tool, ...)` is what the dataset manifest stores under "tools" (by name) and a run's config.json
under "tool_record": `{"signature": {...}, "source": {...}}`. The signature holds the name, the mesh's sha256
(of the file for a mesh, of the built vertices and faces for a built-in), the scale, the object frame's
convention, the axis, tip point and symmetry, and the size; the source says how to load the tool again
(`tool_from_record`). `tool_difference(trained, given)` names the first difference that matters, in one line,
or None: built-in tools are the same when their names are; mesh tools when their file digest, scale and
symmetry are. A bare name (a config.json from before tool records) means that built-in tool.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

import numpy as np

from kinefuse.errors import InputError
from kinefuse.objects.tool import SYMMETRIES, Tool

RECORD_VERSION = 1
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf")
#: longest extent (m) of a hand-held tool: outside it the mesh is almost surely not in metres
PLAUSIBLE_LENGTH_M = (0.01, 0.6)
#: scales suggested by the units check: millimetres, centimetres, inches, metres
_UNIT_SCALES = ((0.001, "millimetres"), (0.01, "centimetres"), (0.0254, "inches"), (1.0, "metres"))
FRAME_CONVENTION = "origin at the bounding-box centre, long axis +z, tip at the +z end, metres"


def is_mesh_spec(spec: str) -> bool:
    """Whether a tool spec names a mesh file (by its suffix) rather than a built-in tool."""
    return Path(str(spec)).suffix.lower() in MESH_SUFFIXES


def check_tool_spec(spec: str, flag: str = "--objects") -> str:
    """A tool spec checked and normalised: a built-in name (or a variant "variant:N") as it is, a mesh file
    as its absolute path.

    Raises:
        InputError: neither a built-in name, a variant nor an existing mesh file (`MESH_SUFFIXES`; one line
            naming `flag`).
    """
    from kinefuse.objects import TOOL_NAMES, is_builtin_name
    from kinefuse.objects.variants import MAX_VARIANT_SEED, VARIANT_PREFIX, is_variant_name

    spec = str(spec).strip()
    if spec.startswith(VARIANT_PREFIX) and not (
        is_variant_name(spec) and int(spec[len(VARIANT_PREFIX) :]) <= MAX_VARIANT_SEED
    ):
        raise InputError(
            f"{flag} {spec!r}: a variant is named variant:N with N an integer in [0, {MAX_VARIANT_SEED}]"
        )
    if is_builtin_name(spec):
        return spec
    if not is_mesh_spec(spec):
        raise InputError(
            f"{flag} {spec!r}: not a built-in tool ({', '.join(TOOL_NAMES)}) nor a mesh file "
            f"({', '.join(MESH_SUFFIXES)}); a procedural variant is variant:N"
        )
    path = Path(spec).expanduser()
    if not path.is_file():
        raise InputError(f"{flag} {spec}: no such mesh file")
    return str(path.resolve())


def check_scale(scale, flag: str = "--tool-scale") -> float:
    if (
        isinstance(scale, bool)
        or not isinstance(scale, int | float)
        or not (np.isfinite(scale) and scale > 0)
    ):
        raise InputError(f"{flag}: must be a positive number (mesh units to metres), got {scale!r}")
    return float(scale)


def units_check(length_m: float, scale: float, path: str, flag: str = "--tool-scale") -> None:
    """Refuse a mesh whose longest extent after `scale` is implausible for a hand-held tool in metres."""
    lo, hi = PLAUSIBLE_LENGTH_M
    if lo <= length_m <= hi:
        return
    raw = length_m / scale
    fits = [(s, u) for s, u in _UNIT_SCALES if lo <= raw * s <= hi and not np.isclose(s, scale)]
    hint = f"; in {fits[0][1]}? try {flag} {fits[0][0]:g}" if fits else f"; set {flag} to its units in metres"
    raise InputError(
        f"mesh {path}: {length_m:.3g} m long with {flag} {scale:g}, a hand-held tool is "
        f"{lo * 100:g}-{hi * 100:g} cm{hint}"
    )


@cache
def _load_mesh_tool(path: str, scale: float, symmetry: str, size: int, mtime_ns: int) -> Tool:
    from kinefuse.objects.mesh_file import read_mesh_file

    del size, mtime_ns  # part of the cache key only: a file rewritten since is loaded again
    loaded = read_mesh_file(path)  # read once: the units check and the tool both use it
    raw = float(np.max(loaded.mesh.extents))
    if np.isfinite(raw) and raw > 0:
        units_check(raw * scale, scale, path)
    return Tool.from_mesh(loaded, symmetry=symmetry, scale=scale)


def resolve_tool(spec: str, scale: float = 1.0, symmetry: str | None = None) -> Tool:
    """The Tool a spec names: a built-in (`get_tool`; `scale` must be 1 and `symmetry` None) or a mesh file,
    loaded with `Tool.from_mesh(path, symmetry=symmetry or "none", scale=scale)` once per process and
    checked for units (`units_check`). Treat it as read-only."""
    from kinefuse.objects import get_tool, is_builtin_name

    scale = check_scale(scale)
    if symmetry is not None and symmetry not in SYMMETRIES:
        raise InputError(f"--tool-symmetry: must be one of {', '.join(SYMMETRIES)}, got {symmetry!r}")
    if is_builtin_name(spec):
        if scale != 1.0 or symmetry is not None:
            raise InputError(
                f"--tool-scale / --tool-symmetry: apply to mesh files, not to the built-in tool {spec!r}"
            )
        return get_tool(spec)
    path = check_tool_spec(spec)
    st = Path(path).stat()
    return _load_mesh_tool(path, scale, symmetry or "none", st.st_size, st.st_mtime_ns)


def _sha256_file(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def mesh_digest(tool: Tool) -> str:
    """sha256 of a tool's mesh in its object frame (vertices float64, faces int64, little-endian)."""
    h = hashlib.sha256(np.ascontiguousarray(tool.mesh.vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(tool.mesh.faces, dtype="<i8").tobytes())
    return h.hexdigest()


def _round(values, nd: int = 6) -> list[float]:
    return [round(float(v), nd) for v in np.asarray(values, dtype=np.float64).ravel()]


def tool_record(tool: Tool, path: str | None = None, scale: float = 1.0, symmetry: str | None = None) -> dict:
    """The "tools" entry of a manifest and the "tool_record" of a config.json: signature and source.

    Args:
        tool: the Tool. path: its mesh file (None: a built-in). scale, symmetry: as given to `resolve_tool`.
    """
    builtin = path is None
    return {
        "signature": {
            "version": RECORD_VERSION,
            "name": tool.name,
            "builtin": builtin,
            "mesh_sha256": mesh_digest(tool) if builtin else _sha256_file(path),
            "scale": float(scale),
            "frame": FRAME_CONVENTION,
            "axis": _round(tool.axis),
            "tip_point": _round(tool.tip_point),
            "symmetry": tool.symmetry,
            "diameter_m": round(float(tool.diameter), 6),
            "extents_m": _round(tool.mesh.extents),
        },
        "source": {"builtin": tool.name}
        if builtin
        else {"mesh": str(Path(path).resolve()), "scale": float(scale), "symmetry": symmetry},
    }


def spec_record(spec: str, scale: float = 1.0, symmetry: str | None = None) -> dict:
    """`tool_record` of the tool a spec names (`resolve_tool`)."""
    tool = resolve_tool(spec, scale, symmetry)
    if is_mesh_spec(spec):
        return tool_record(tool, check_tool_spec(spec), scale, symmetry)
    return tool_record(tool)


def record_signature(record) -> dict:
    """The signature in a tool record; a bare name (a config.json from before records) is that built-in."""
    if isinstance(record, dict) and isinstance(record.get("signature"), dict):
        return record["signature"]
    if isinstance(record, str) and record:
        return {"name": record, "builtin": True}
    raise InputError(f"tool record: expected a record or a built-in tool name, got {record!r}")


def tool_spec_of(record) -> tuple[str, float, str | None]:
    """(spec, scale, symmetry) to give `resolve_tool` (or an EpisodeConfig) for a record or a bare name."""
    if isinstance(record, str):
        return record, 1.0, None
    src = record.get("source") or {}
    if "mesh" in src:
        return str(src["mesh"]), float(src.get("scale", 1.0)), src.get("symmetry")
    return str(src.get("builtin", record_signature(record)["name"])), 1.0, None


def tool_from_record(record, where: str = "tool record") -> Tool:
    """Load the tool a record (or a bare built-in name) describes and check that it is still the recorded one.

    Raises:
        InputError: the mesh file is gone or no longer has the recorded digest (one line naming `where`).
    """
    from kinefuse.objects.variants import is_variant_name

    spec, scale, symmetry = tool_spec_of(record)
    sig = record_signature(record)
    if sig.get("builtin", True) and is_variant_name(spec) and sig.get("mesh_sha256"):
        tool = resolve_tool(spec)
        if mesh_digest(tool) != sig["mesh_sha256"]:  # the generator changed since the record was made
            raise InputError(
                f"{where}: tool {spec!r} as built by this version (mesh sha256 {mesh_digest(tool)[:12]}) is "
                f"not the recorded one ({str(sig['mesh_sha256'])[:12]}); the variant generator changed"
            )
        return tool
    if not sig.get("builtin", True):
        if not Path(spec).is_file():
            raise InputError(f"{where}: the mesh of tool {sig['name']!r}, {spec}, no longer exists")
        digest = _sha256_file(spec)
        if digest != sig.get("mesh_sha256"):
            raise InputError(
                f"{where}: the mesh of tool {sig['name']!r}, {spec}, changed since it was recorded "
                f"(sha256 {digest[:12]}, recorded {str(sig.get('mesh_sha256'))[:12]})"
            )
    return resolve_tool(spec, scale, symmetry)


def tool_difference(trained, given, against: str = "the model was trained on") -> str | None:
    """The first difference between two tool records (or signatures, or bare built-in names) that matters to
    a model, in one line; None when they are the same tool. `against` says what `trained` is the tool of."""
    a = trained if isinstance(trained, dict) and "source" not in trained else record_signature(trained)
    b = given if isinstance(given, dict) and "source" not in given else record_signature(given)
    lead = f"tool {b['name']!r} is not the tool {against} ({a['name']!r})"
    a_builtin, b_builtin = a.get("builtin", True), b.get("builtin", True)
    if a_builtin != b_builtin:
        kind = {True: "a built-in tool", False: "a mesh file"}
        return f"{lead}: {kind[b_builtin]}, not {kind[a_builtin]}"
    if a_builtin:
        return None if a["name"] == b["name"] else lead
    if a.get("mesh_sha256") != b.get("mesh_sha256"):
        return f"{lead}: mesh sha256 {str(b.get('mesh_sha256'))[:12]}, not {str(a.get('mesh_sha256'))[:12]}"
    for key in ("scale", "symmetry"):
        if a.get(key) != b.get(key):
            return f"{lead}: {key} {b.get(key)}, not {a.get(key)}"
    return None


def config_tool(config: dict, where: str = "config.json") -> Tool:
    """The tool of a run's config.json: its "tool_record", else the built-in named by "tool".

    Raises:
        InputError: the run was trained on a family of tools (`is_tool_family`): which one to use is the
            caller's to say (the data's, or a Tool given explicitly).
    """
    if is_tool_family(config):
        names = ", ".join(config_tool_names(config))
        raise InputError(
            f"{where}: the model was trained on {len(config['tools'])} tools ({names}); name the tool to "
            "use (e.g. Tracker.from_run(..., tool=...)); any tool works, seen in training or not"
        )
    return tool_from_record(config.get("tool_record") or config["tool"], where)


def config_tool_record(config: dict) -> dict | str:
    """A run's tool record, or the bare built-in name of a config.json from before tool records; for a run
    trained on a family of tools, the first of them (`config_tool_records` has them all)."""
    return config.get("tool_record") or config["tool"]


def config_tool_records(config: dict) -> list:
    """Every tool a run was trained on: config.json's "tools" (records, in name order) for a run of several,
    else its one tool, `config_tool_record` (a record, or a bare built-in name for a config.json from before
    records: "tool_record" stays what a run of one tool is read by, as before tool families)."""
    records = config.get("tools")
    if isinstance(records, list) and len(records) > 1:
        return list(records)
    return [config_tool_record(config)]


def config_tool_names(config: dict) -> list[str]:
    """The names of the tools a run was trained on (`config_tool_records`)."""
    return [record_signature(r)["name"] for r in config_tool_records(config)]


def is_tool_family(config: dict) -> bool:
    """Whether a run was trained on more than one tool: such a model is meant for any tool, seen or not."""
    return len(config_tool_records(config)) > 1


def unseen_tool(config: dict, record) -> str | None:
    """None when the tool `record` (a record, signature or bare built-in name) is one the run was trained on;
    else one line saying so: for a run of one tool, how it differs from that tool (`tool_difference`); for a
    family, that it is not among them."""
    records = config_tool_records(config)
    if any(tool_difference(r, record) is None for r in records):
        return None
    if len(records) == 1:
        return tool_difference(records[0], record)
    sig = record if isinstance(record, dict) and "source" not in record else record_signature(record)
    name = sig["name"]
    return (
        f"tool {name!r} is not among the {len(records)} tools the model was trained on "
        f"({', '.join(config_tool_names(config))})"
    )
