"""The launcher's one error (deploy/swarm.py and its collaborators raise it)."""


class SwarmError(RuntimeError):
    """The run could not go on (a child failed to start, the world died...)."""
