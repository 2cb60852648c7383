"""dsn_nav plant simulator node: publishes the simulated plant from dsn_core."""
