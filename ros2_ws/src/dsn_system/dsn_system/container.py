"""A node container: several nodes of a run in one process (one Context, one executor).

ROS 2's composition, for dsn_nav's nodes: each node stays its own rclpy node, with its own
name, parameters, endpoints and sent counts, exactly as its own process would have it; only
the process, the DDS participant and the executor are shared. ``scripts/launch.sh --group``
starts the sensors this way (``docs/PROTOCOL.md``, *Processes*)::

    node_container EXECUTABLE --ros-args ARGS... [--node EXECUTABLE --ros-args ARGS...]...

Each ``EXECUTABLE --ros-args ARGS`` is one node's command line as it would start alone
(:meth:`dsn_system.run.NodeSpec.argv`: the executable, by path or name, then its
``--params-file``, ``-p`` and ``-r`` arguments, ``-r __node:=NAME`` included); ``--node``
separates the nodes. The process ends when every node has finished its job (or on
SIGINT/SIGTERM), each node closed and its sent counts written as :func:`dsn_runtime.runtime.run`
does for one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import functools
from pathlib import Path
import sys

from dsn_runtime.runtime import LockStepNode, run_nodes
from dsn_system.inprocess import NODE_CLASSES

#: Separates two nodes' command lines.
SEPARATOR = '--node'


class UsageError(ValueError):
    """A container command line that does not name its nodes."""


def parse(argv: Sequence[str]) -> list[tuple[str, list[str]]]:
    """``(executable, node args)`` of every node of a container command line."""
    chunks: list[list[str]] = [[]]
    for a in argv:
        if a == SEPARATOR:
            chunks.append([])
        else:
            chunks[-1].append(a)
    out = []
    for chunk in chunks:
        if not chunk:
            msg = 'an empty node command line (two --node in a row, or none after it)'
            raise UsageError(msg)
        exe = Path(chunk[0]).name
        if exe not in NODE_CLASSES:
            msg = f'unknown node executable {chunk[0]!r} (one of {sorted(NODE_CLASSES)})'
            raise UsageError(msg)
        if chunk[1:2] != ['--ros-args']:
            msg = f'{exe}: its arguments must start with --ros-args, got {chunk[1:2]}'
            raise UsageError(msg)
        out.append((exe, chunk[1:]))
    return out


def factories(argv: Sequence[str]) -> list[Callable[[], LockStepNode]]:
    """One constructor per node of the command line, each with its own ``cli_args``."""
    return [functools.partial(NODE_CLASSES[exe], cli_args=args) for exe, args in parse(argv)]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (``node_container``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        made = factories(argv)
    except UsageError as exc:
        print(f'node_container: error: {exc}', file=sys.stderr)
        return 2
    run_nodes(made, [sys.argv[0]])
    return 0


if __name__ == '__main__':
    sys.exit(main())
