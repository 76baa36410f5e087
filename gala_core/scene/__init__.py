"""GaLa Step 1, the scene as a hypergraph: detection (objects x_i = (p_i, c_i, s_i)), the
layout that places scene-graph objects, DBSCAN hyperedges, area labels z_i and
counterfactual attribute scores r_j."""
