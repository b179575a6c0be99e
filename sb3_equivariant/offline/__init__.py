"""Offline RL: Minari datasets from SB3 agents and (equivariant) Decision Transformers."""
