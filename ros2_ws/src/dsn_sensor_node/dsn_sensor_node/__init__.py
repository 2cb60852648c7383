"""dsn_nav sensor node: translates messages to and from dsn_core estimator calls."""
