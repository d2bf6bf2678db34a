"""What one robot knows of the house, built only from its own observations
and poses: the semantic map, the waypoint graph, and the rooms."""
