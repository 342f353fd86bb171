"""Operators for the consensus_env environments (scripted and learned) and the manipulability
benchmark built on them."""
