import sys, numpy as np
sys.path.insert(0, __import__("os").path.dirname(__file__))  # expert_cap.py beside this file
from multiprocessing import get_context
from hybrid_cola.bench.runner import heldout_episode_configs
from expert_cap import run
if __name__ == "__main__":
    cap, gain = float(sys.argv[1]), float(sys.argv[2])
    cfgs = heldout_episode_configs(40)
    with get_context("spawn").Pool(2) as pool:
        res = pool.map(run, [(c, cap, gain) for c in cfgs])
    a = np.array([[r[5] or np.nan, r[6] or np.nan, r[7] or np.nan] for r in res], float)
    rnd = [r[4] for r in res if r[0] == "random"]
    print(f"expert cap {cap} gain {gain} on heldout: falls {sum(r[4] for r in res)}/40 (random {sum(rnd)}/{len(rnd)}) force {np.nanmean(a[:,0]):.2f} vel {np.nanmean(a[:,1]):.3f}")
