# DBSCAN D(P, eps, MinPts) over object positions; noise: singleton | nearest.
# eps is each benchmark's own (benchmarks.<name>.cluster_eps: its unit, e.g. metres on ALFRED).
min_samples: 2
noise: singleton
