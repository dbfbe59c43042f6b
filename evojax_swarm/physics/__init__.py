"""Physics back-ends of evojax_swarm: ``active2d`` (overdamped active discs) and ``mjx``."""
