import sys, numpy as np
from multiprocessing import get_context
from hybrid_cola.bench.runner import SuiteSpec
from hybrid_cola.learning import expert as ex_mod
from hybrid_cola.learning.residual import policy_goal, ResidualPolicyController
from hybrid_cola.controllers.admittance import heading_yaw_rad
from hybrid_cola.sim.episode import EpisodeSim
from hybrid_cola.types import RobotCommand
from hybrid_cola.mathutil import yaw_rotation_2d
def run(args):
    cfg, cap, gain = args[:3]
    ky = args[3] if len(args) > 3 else 1.0
    ctrl = ResidualPolicyController("follower")
    sim = EpisodeSim(cfg, controller=ctrl)
    while not sim.done:
        ref = sim.scenario.reference(sim.t_s)
        goal = sim.goal_command(sim.t_s, ref)
        yaw = heading_yaw_rad(sim.scene.data.qpos[3:7])
        f = yaw_rotation_2d(yaw).T @ np.asarray(sim.last_partner_force[:2], float)
        v = np.clip(gain * f, -cap, cap) * np.array([1.0, ky])
        target = RobotCommand(goal.vx_mps + v[0], goal.vy_mps + v[1], goal.wz_radps, goal.root_height_m)
        ctrl.set_action(ex_mod.expert_command_action(policy_goal("follower", goal), target, ctrl.cfg))
        for _ in range(4):
            if sim.physics_step(): break
    r = sim.result()
    return (cfg.scenario, cfg.object, cfg.seed, cfg.speed_mps, r.fell, r.metrics.get("partner_force_N"), r.metrics.get("lin_vel_err_mps"), r.metrics.get("height_err_m"))
if __name__ == "__main__":
    cap, gain = float(sys.argv[1]), float(sys.argv[2])
    cfgs = SuiteSpec("collab", ("wbc",), 5).episode_configs()
    with get_context("spawn").Pool(2) as pool:
        res = pool.map(run, [(c, cap, gain) for c in cfgs])
    falls = {}
    for r in res:
        if r[4]: falls[r[0]] = falls.get(r[0], 0) + 1
    a = np.array([[r[5] or np.nan, r[6] or np.nan, r[7] or np.nan] for r in res], float)
    print(f"cap {cap} gain {gain}: success {len(res)-sum(r[4] for r in res)}/{len(res)} force {np.nanmean(a[:,0]):.2f} vel {np.nanmean(a[:,1]):.3f} h {np.nanmean(a[:,2]):.3f} falls {falls}", flush=True)
