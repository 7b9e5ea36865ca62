"""Tool objects: meshes in the object frame (watertight for the built-ins; a user's file as it comes,
`objects/mesh_file.py`), model points, diameter, tip, symmetry, textures.

Object frame: origin at the bounding-box centre, long axis +z, tip at the +z end; metres. Signed distances
are positive inside. See docs/objects.md.
"""

from __future__ import annotations

from functools import cache

from kinefuse.errors import InputError
from kinefuse.objects.catalog import BUILDERS
from kinefuse.objects.mjspec import add_to_spec, mjspec_meshes
from kinefuse.objects.record import (
    MESH_SUFFIXES,
    check_tool_spec,
    config_tool,
    config_tool_names,
    config_tool_record,
    config_tool_records,
    is_mesh_spec,
    is_tool_family,
    resolve_tool,
    spec_record,
    tool_difference,
    tool_from_record,
    tool_record,
    tool_spec_of,
    unseen_tool,
)
from kinefuse.objects.tool import Tool
from kinefuse.objects.variants import is_variant_name, make_variant, variant_seed

TOOL_NAMES: tuple[str, ...] = tuple(BUILDERS)


@cache
def _cached_tool(name: str) -> Tool:
    if is_variant_name(name):
        return make_variant(variant_seed(name))
    return BUILDERS[name]()


def is_builtin_name(name) -> bool:
    """Whether `name` is a tool our code builds: one of TOOL_NAMES or a procedural variant "variant:N"."""
    return isinstance(name, str) and (name in BUILDERS or is_variant_name(name))


def get_tool(name: str) -> Tool:
    """The built-in tool `name` (one of TOOL_NAMES, or "variant:N": `kinefuse.objects.variants`), built once
    and cached; treat it as read-only."""
    if not is_builtin_name(name):
        raise InputError(
            f"tool name {name!r}: unknown, expected one of {', '.join(TOOL_NAMES)} or variant:N (N >= 0)"
        )
    if is_variant_name(name):
        variant_seed(name)  # a seed out of range is refused before the cache
    return _cached_tool(name)


__all__ = [
    "MESH_SUFFIXES",
    "TOOL_NAMES",
    "Tool",
    "add_to_spec",
    "check_tool_spec",
    "config_tool",
    "config_tool_names",
    "config_tool_record",
    "config_tool_records",
    "get_tool",
    "is_builtin_name",
    "is_mesh_spec",
    "is_tool_family",
    "is_variant_name",
    "make_variant",
    "mjspec_meshes",
    "resolve_tool",
    "spec_record",
    "tool_difference",
    "tool_from_record",
    "tool_record",
    "tool_spec_of",
    "unseen_tool",
]
