"""Wiring of a dsn_nav run: which nodes, with which parameters, and the tools built on it.

``inprocess`` the whole system in one process (tests, benchmarks);
``intruder``  an attacker process for the bad-input tests.
"""
