"""Runtime shared by every dsn_nav node process.

``runtime``  the lock-step node base (:class:`~dsn_runtime.runtime.LockStepNode`), executor
             choice and spin loop, the start-up gate, endpoint matching and the scenario
             cache / path resolution.
"""
