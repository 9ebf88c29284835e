"""nao_mjx: stable sitting poses for NAO by a genetic algorithm over batched MJX rollouts."""

__version__ = "0.1.0"
