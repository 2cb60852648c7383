"""Shared pytest fixtures for dsn_nav.

ROS isolation, in the style of ros2/rclpy ``test/``:

* At session start (``pytest_configure``) a free ``ROS_DOMAIN_ID`` is reserved with
  ``domain_coordinator.domain_id()`` and exported to ``os.environ`` for the whole test process,
  so that every ``rclpy.init`` and every child process started by a test sees it. The
  reservation (a bound socket on port 32768 + id) is held until ``pytest_unconfigure``, so
  concurrent test processes on the machine never share a domain.
* ``ros_context`` gives each test a fresh ``rclpy.context.Context``; create every node and
  executor with ``context=ros_context`` and destroy them (reverse order, in ``finally``) before
  the fixture shuts the context down.

rclpy and domain_coordinator are imported lazily, so ROS-free core tests do not need them.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import os
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from rclpy.context import Context

    from dsn_core.scenario import Scenario


_DOMAIN_STACK = pytest.StashKey[contextlib.ExitStack]()
_DOMAIN_ID = pytest.StashKey[int | None]()


def pytest_configure(config: pytest.Config) -> None:
    """Reserve a ROS domain id for this test process and export ``ROS_DOMAIN_ID``."""
    stack = contextlib.ExitStack()
    config.stash[_DOMAIN_STACK] = stack
    try:
        import domain_coordinator
    except ImportError:
        config.stash[_DOMAIN_ID] = None
        return
    domain_id = stack.enter_context(domain_coordinator.domain_id())
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    config.stash[_DOMAIN_ID] = domain_id


def pytest_unconfigure(config: pytest.Config) -> None:
    """Release the domain id reserved in :func:`pytest_configure`."""
    stack = config.stash.get(_DOMAIN_STACK, None)
    if stack is not None:
        stack.close()


def pytest_report_header(config: pytest.Config) -> str:
    """Show the reserved domain id in the pytest header."""
    domain_id = config.stash.get(_DOMAIN_ID, None)
    if domain_id is None:
        return 'ROS_DOMAIN_ID: not reserved (domain_coordinator not installed)'
    return f'ROS_DOMAIN_ID: {domain_id} (reserved via domain_coordinator)'


@pytest.fixture(scope='session')
def ros_domain_id(pytestconfig: pytest.Config) -> int:
    """Return the ``ROS_DOMAIN_ID`` reserved for this test process (1..100)."""
    domain_id = pytestconfig.stash.get(_DOMAIN_ID, None)
    if domain_id is None:
        pytest.skip('domain_coordinator is not installed; cannot isolate ROS tests')
    return domain_id


@pytest.fixture
def ros_context(ros_domain_id: int) -> Iterator[Context]:
    """Yield a fresh, initialised rclpy ``Context`` on the reserved domain; shut it down after."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture(scope='session')
def paper() -> Scenario:
    """The seed scenario (``scenarios/paper.yaml``), loaded once (a Scenario is immutable)."""
    from dsn_core.scenario import load_scenario

    from helpers import PAPER
    return load_scenario(PAPER)


@pytest.fixture(scope='session')
def mixed() -> Scenario:
    """The second shipped scenario (``scenarios/mixed.yaml``), loaded once."""
    from dsn_core.scenario import load_scenario

    from helpers import MIXED
    return load_scenario(MIXED)
