# DBSCAN D(P, eps, MinPts) over object positions; noise: singleton | nearest
eps: 1.0
min_samples: 2
noise: singleton
