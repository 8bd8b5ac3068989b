"""Process entry points of the distributed swarm (one OS process per node).

The centralized reference (`manet-mesh sim`) runs the same `manet_mesh.node.Node` code in one
process; the per-node processes over Zenoh are built on it (manet_mesh/swarm).
"""
