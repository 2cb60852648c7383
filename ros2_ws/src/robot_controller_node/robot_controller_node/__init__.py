"""dsn_nav robot controller node: translates messages to and from dsn_core controller calls."""
