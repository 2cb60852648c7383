"""The ``ros2msg`` schema text of the dsn_interfaces types, for bags and live views.

A bag (and a Foxglove channel) describes each topic's type by its ``.msg`` text followed by the
definitions of the types it uses (``std_msgs/Header``, ``builtin_interfaces/Time``). The
``.msg`` files are the installed ones (``share/dsn_interfaces/msg``), the very files the
typesupport was generated from.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory

#: The interface package of the protocol.
PACKAGE = 'dsn_interfaces'


@functools.lru_cache(maxsize=1)
def msg_files() -> dict[str, str]:
    """``{'dsn_interfaces/msg/Name': .msg text}`` of every installed dsn_interfaces message."""
    share = Path(get_package_share_directory(PACKAGE)) / 'msg'
    return {f'{PACKAGE}/msg/{f.stem}': f.read_text(encoding='utf-8')
            for f in sorted(share.glob('*.msg'))}


def register(typestore: Any) -> Any:
    """Add the dsn_interfaces types to a rosbags ``Typestore`` (which already knows the
    standard Jazzy types they use) and return it."""
    from rosbags.typesys import get_types_from_msg
    types: dict[str, Any] = {}
    for name, text in msg_files().items():
        types.update(get_types_from_msg(text, name))
    typestore.register(types)
    return typestore


def msgdef(typestore: Any, msgtype: str) -> str:
    """The ``ros2msg`` schema of ``msgtype`` (its definition and its dependencies')."""
    text, _ = typestore.generate_msgdef(msgtype, ros_version=2)
    return str(text)
