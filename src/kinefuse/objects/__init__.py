"""Tool objects: watertight meshes in the object frame, model points, diameter, tip, symmetry.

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
    config_tool_record,
    is_mesh_spec,
    resolve_tool,
    spec_record,
    tool_difference,
    tool_from_record,
    tool_record,
    tool_spec_of,
)
from kinefuse.objects.tool import Tool

TOOL_NAMES: tuple[str, ...] = tuple(BUILDERS)


@cache
def _cached_tool(name: str) -> Tool:
    return BUILDERS[name]()


def get_tool(name: str) -> Tool:
    """The built-in tool `name` (one of TOOL_NAMES), built once and cached; treat it as read-only."""
    if name not in BUILDERS:
        raise InputError(f"tool name {name!r}: unknown, expected one of {', '.join(TOOL_NAMES)}")
    return _cached_tool(name)


__all__ = [
    "MESH_SUFFIXES",
    "TOOL_NAMES",
    "Tool",
    "add_to_spec",
    "check_tool_spec",
    "config_tool",
    "config_tool_record",
    "get_tool",
    "is_mesh_spec",
    "mjspec_meshes",
    "resolve_tool",
    "spec_record",
    "tool_difference",
    "tool_from_record",
    "tool_record",
    "tool_spec_of",
]
