"""Where the bench episodes and the training env workers run: the optional Ray backend
(`parallel.ray_backend`); the local multiprocessing backends live with their users
(`bench.runner`, `learning.vec_env`)."""
