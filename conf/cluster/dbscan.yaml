# DBSCAN D(P, eps, MinPts) over object positions; noise: singleton | nearest
# eps: the dataset's own unit when it sets dataset.cluster_eps (ALFRED: metres), else 1.0
eps: ${oc.select:dataset.cluster_eps,1.0}
min_samples: 2
noise: singleton
