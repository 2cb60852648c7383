"""Message contract of dsn_nav: topic names, QoS profiles and message encode/decode.

``topics``   topic names and QoS profiles;
``messages`` typed messages with ``encode()`` / ``decode()`` to standard ROS 2 messages;
``runtime``  the small pieces every node process shares (executor choice, spin loop,
             endpoint matching, scenario path resolution).
"""
