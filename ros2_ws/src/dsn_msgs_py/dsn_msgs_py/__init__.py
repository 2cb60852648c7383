"""Message contract of dsn_nav over the dsn_interfaces types (imports nothing of dsn_core).

``topics``   topic names, QoS profiles and the message type of every topic;
``messages`` typed messages with ``encode()`` / ``decode()``, and HMAC authentication;
``codec``    CDR framers and fast readers generated from each type's field description;
``schemas``  the ``ros2msg`` schema text of the dsn_interfaces types (for bags);
``errors``   ``DecodeError`` (with its reason class) and ``AuthError``.
"""
