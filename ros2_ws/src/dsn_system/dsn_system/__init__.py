"""Wiring of a dsn_nav run: which nodes, with which parameters, and the tools built on it.

``run``       the one definition of a run: :class:`~dsn_system.run.NodeSpec` per node, from
              :func:`~dsn_system.run.run_nodes`, and the processes they run in
              (:func:`~dsn_system.run.processes`, ``launch.sh --group``);
``container`` several nodes in one process (a node container);
``inprocess`` the whole system in one process (tests, benchmarks);
``launch``    the Python steps of ``scripts/launch.sh`` (``python -m dsn_system.launch ...``);
``intruder``  an attacker process for the bad-input tests.
"""
