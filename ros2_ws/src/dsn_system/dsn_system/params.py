"""A run's parameter overrides: ``scripts/launch.sh --params FILE``.

``FILE`` is a ROS 2 parameters YAML, as ``--ros-args --params-file`` reads it: node names
(``robot``, ``sensor_3``, ``/robot``; ``/**`` for every node) mapping to
``{ros__parameters: {name: value}}``. Every node of the run gets the checked copy
(``OUT/params.yaml``) as a second ``--params-file``, after its shipped
``share/<package>/config/<executable>.yaml`` (so the file overrides the shipped defaults) and
before the run's own ``-p`` values (which win).

ROS itself ignores a node name or a parameter that no node declares, and a parameter that a
``-p`` of the run sets; a value of the wrong type stops the node at start-up with a
traceback. So the file is checked against the run first, and every such case is one error:

- a node name that is not a node of this run;
- a parameter that the targeted node(s) do not have (their shipped YAML lists every one);
- a parameter that launch.sh sets itself (the scenario, seed, bounds, ...: use its flags);
- a value whose type is not the shipped default's (an integer for a float parameter is
  written as a float: ``probe_after: 60`` means 60.0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from dsn_system.run import NodeSpec

#: The node name that stands for every node.
ALL_NODES = '/**'


class ParamsError(ValueError):
    """A ``--params`` file that does not fit the run (the message says what and where)."""


def _shipped(spec: NodeSpec, prefix: Path) -> dict[str, Any]:
    """The parameters and defaults of ``spec``'s shipped YAML."""
    doc = yaml.safe_load(spec.params_file(prefix).read_text(encoding='utf-8'))
    return dict(doc[ALL_NODES]['ros__parameters'])


def _typed(value: Any, default: Any, where: str) -> Any:
    """``value`` as the type of ``default`` (an int for a float is widened), or an error."""
    kind = type(default)
    if isinstance(value, bool) or isinstance(default, bool):
        ok = isinstance(value, bool) and isinstance(default, bool)
    elif kind is float and isinstance(value, int):
        return float(value)
    else:
        ok = isinstance(value, kind)
    if not ok:
        raise ParamsError(f'{where}: {value!r} is of type {type(value).__name__}, the '
                          f'parameter of type {kind.__name__} (default {default!r})')
    return value


def load_overrides(path: Path | str, specs: Sequence[NodeSpec],
                   prefix: Path | str) -> dict[str, dict[str, Any]]:
    """The overrides of ``path`` for the run of ``specs``, checked (see the module), keyed by
    node name (or :data:`ALL_NODES`), values typed as the shipped defaults."""
    path, prefix = Path(path), Path(prefix)
    try:
        doc = yaml.safe_load(path.read_text(encoding='utf-8'))
    except OSError as exc:
        raise ParamsError(f'--params: cannot read {path}: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        raise ParamsError(f'--params {path}: not YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(doc, dict) or not doc:
        raise ParamsError(f'--params {path}: expected node names mapping to '
                          '{ros__parameters: {name: value}}')
    by_name = {s.name: s for s in specs}
    shipped: dict[str, dict[str, Any]] = {}
    files: dict[Path, dict[str, Any]] = {}
    out: dict[str, dict[str, Any]] = {}
    for key, body in doc.items():
        name = key if key == ALL_NODES else str(key).lstrip('/')
        if name != ALL_NODES and name not in by_name:
            raise ParamsError(f"--params {path}: {key!r} is not a node of this run (its nodes: "
                              f"{', '.join(by_name)}; {ALL_NODES} for all)")
        if (not isinstance(body, dict) or set(body) != {'ros__parameters'}
                or not isinstance(body['ros__parameters'], dict)):
            raise ParamsError(f'--params {path}: {key!r} must map to '
                              '{ros__parameters: {name: value}}')
        targets = list(by_name.values()) if name == ALL_NODES else [by_name[name]]
        for s in targets:
            if s.name not in shipped:
                f = s.params_file(prefix)       # one read per file (the sensors share one)
                if f not in files:
                    files[f] = _shipped(s, prefix)
                shipped[s.name] = files[f]
        typed: dict[str, Any] = {}
        for param, value in body['ros__parameters'].items():
            where = f'--params {path}: {key}.{param}'
            having = [s for s in targets if param in shipped[s.name]]
            if not having:
                known = sorted(set().union(*(shipped[s.name] for s in targets)))
                raise ParamsError(f"{where}: no such parameter of {name} (its parameters: "
                                  f"{', '.join(known)})")
            set_by_run = [s.name for s in having if param in s.params]
            if set_by_run:
                raise ParamsError(f"{where}: launch.sh sets it for {', '.join(set_by_run)} "
                                  '(from its own options: use those)')
            for s in having:
                typed[param] = _typed(value, shipped[s.name][param], where)
        out[name] = typed
    return out


def write_overrides(overrides: dict[str, dict[str, Any]], path: Path | str) -> Path:
    """``overrides`` as a ROS 2 parameters file at ``path``."""
    path = Path(path)
    doc = {name: {'ros__parameters': values} for name, values in overrides.items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding='utf-8')
    return path


def with_overrides(specs: Sequence[NodeSpec], path: Path | str) -> list[NodeSpec]:
    """``specs``, every node reading the overrides file ``path`` after its shipped one."""
    return [replace(s, extra_params_files=(*s.extra_params_files, str(path))) for s in specs]
