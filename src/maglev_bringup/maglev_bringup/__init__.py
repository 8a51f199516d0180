"""Entry scripts that start and reap the node graph, and the ./maglev command line."""
