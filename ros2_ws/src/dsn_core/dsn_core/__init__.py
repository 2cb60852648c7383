"""dsn_core: the ROS-free core of dsn_nav.

Everything the system computes lives here, in pure numpy/scipy: scenario loading and
validation (:mod:`~dsn_core.scenario`), gain design (:mod:`~dsn_core.design`), references,
the sensor estimator (:mod:`~dsn_core.estimator`), the robot's event-triggered controller
(:mod:`~dsn_core.controller`), the trigger bounds (:mod:`~dsn_core.bounds`), the reference
simulator (:mod:`~dsn_core.simulate`), the vectorised Monte Carlo engine
(:mod:`~dsn_core.montecarlo`) and the named random streams (:mod:`~dsn_core.rng`).
"""

__version__ = '0.1.0'
