"""The method registry: ``register_method_spec``, ``get_method``, ``list_methods``, ``select``
(names and groups) and ``describe_methods`` (the CLI's ``--list-methods``)."""

from __future__ import annotations

from collections.abc import Iterable

from ..errors import Corri2pError
from .spec import GROUPS, MethodSpec

__all__ = ["register_method_spec", "get_method", "list_methods", "group_members", "select",
           "describe_methods"]

_SPECS: dict[str, MethodSpec] = {}
# groups whose members are the union of other groups (besides their explicit members)
_UNIONS = {"ablations": ("table2", "table3", "fig7")}


def register_method_spec(spec: MethodSpec) -> MethodSpec:
    """Add a method; a second spec under a registered name, or an unknown group, raises."""
    if spec.name in _SPECS and _SPECS[spec.name] != spec:
        raise Corri2pError(f"method {spec.name!r} is already registered")
    if spec.name in GROUPS:
        raise Corri2pError(f"method name {spec.name!r} is a group name")
    bad = [g for g in spec.groups if g not in GROUPS]
    if bad:
        raise Corri2pError(f"method {spec.name!r}: unknown groups {bad}; known: {GROUPS}")
    _SPECS[spec.name] = spec
    return spec


def get_method(name: str) -> MethodSpec:
    if name not in _SPECS:
        raise Corri2pError(f"unknown method {name!r}; known: {', '.join(_SPECS)} "
                           f"(groups: {', '.join(GROUPS)})")
    return _SPECS[name]


def list_methods() -> list[MethodSpec]:
    """Every registered method, in registration order."""
    return list(_SPECS.values())


def _in_group(spec: MethodSpec, group: str) -> bool:
    if group == "all" or group in spec.groups:
        return True
    return any(g in spec.groups for g in _UNIONS.get(group, ()))


def group_members(group: str) -> list[MethodSpec]:
    """The methods of a group (``all``: every method; ``ablations``: tables II, III, Fig. 7)."""
    if group not in GROUPS:
        raise Corri2pError(f"unknown group {group!r}; known: {', '.join(GROUPS)}")
    return [s for s in _SPECS.values() if _in_group(s, group)]


def select(names_or_groups: Iterable[str]) -> list[MethodSpec]:
    """Resolve method names and group names (comma-separated entries allowed) into the
    methods, each once, in the order first asked for; an unknown token raises."""
    out: dict[str, MethodSpec] = {}
    for entry in names_or_groups:
        for token in (t.strip() for t in str(entry).split(",")):
            if not token:
                continue
            specs = group_members(token) if token in GROUPS else [get_method(token)]
            for s in specs:
                out.setdefault(s.name, s)
    if not out:
        raise Corri2pError("no method selected")
    return list(out.values())


def describe_methods() -> str:
    """A table of every method: name, label, network(s), pipeline, samplers / solver, groups."""
    from tabulate import tabulate

    rows = []
    for s in _SPECS.values():
        o = s.options
        how = (f"{o.get('img_sampler', 'score')}/{o.get('pc_sampler', 'score')}, "
               if s.pipeline == "correspondence" else "") + str(o.get("solver", "default"))
        nets = s.network + (f" (+ scores of {s.score_network})" if s.score_network else "")
        rows.append((s.name, s.label, nets, s.pipeline, how, " ".join(s.groups)))
    return tabulate(rows, headers=("name", "label", "network", "pipeline", "IMG/PC, solver",
                                   "groups"))
