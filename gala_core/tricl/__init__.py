"""GaLa Step 2, hypergraph knowledge: node and hyperedge texts, the Tri-View HyperGraph
contrastive encoder (TriCL), and the refined hypergraph G_k the planner's prompt carries."""
