"""One robot: its loop (`agent`, split along the paper's lines into `explore`,
`rooms`, `goal` and `team_link`), perception (map, waypoint graph, rooms),
motion planning, room descriptions and the map-less test policies."""
