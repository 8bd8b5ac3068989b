"""Communication model (Section 3): radio graph, reachability, bridge, virtual chain."""
