"""Message contract of dsn_nav: topic names, QoS profiles and message encode/decode."""
