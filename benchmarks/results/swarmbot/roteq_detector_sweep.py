"""How many of the 20 generalization trials count as a rotational equilibrium under other
readings of the paper's undefined detector (Tables III and V: star 8 has 4, square + object 8
in the paper's simulation): window, how far the formation turns about its centre, how little
the centre moves. The committed best controller, the study's trials (seed 2, 250 cycles).

    python benchmarks/results/swarmbot/roteq_detector_sweep.py > benchmarks/results/swarmbot/roteq_detector_sweep.jsonl
"""
import itertools, json, math
import numpy as np
from evojax_swarm import experiment
from evojax_swarm.config import load
from evojax_swarm.studies import coordinated_motion as cm

params = load("coordinated_motion_generalization")["experiment"]
base = experiment.build(load("coordinated_motion")).task
theta = np.load("benchmarks/results/swarmbot/best_controller.npy")
for name in ("square 4", "star 8", "square 4, + object"):
    task = cm._condition_task(base, name, params["n_steps"], params["conditions"][name])
    fitness, comps, traj = cm.record_trials(task, theta, params["n_trials"], params["trial_seed"])
    dt, full = task.control_dt, task.max_wheel_speed * task.geometry.wheel_radius
    for window, turn_deg, creep in itertools.product((5.0, 10.0, 15.0), (90.0, 180.0, 360.0), (0.1, 0.2, 0.4)):
        n = 0
        for i in range(params["n_trials"]):
            xy, c = traj["turret_xy"][i], traj["centre"][i]
            k = min(int(round(window / dt)), len(c))
            rel = xy[-k:] - c[-k:, None, :]
            far = np.linalg.norm(rel, axis=-1)[0] > 0.02
            angle = np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=0)
            turned = np.abs(angle[-1, far] - angle[0, far]).mean() if far.any() else 0.0
            moved = np.linalg.norm(c[-1] - c[-k])
            n += bool(turned > math.radians(turn_deg) and moved < creep * full * (k - 1) * dt)
        print(json.dumps({"condition": name, "window_s": window, "turn_deg": turn_deg, "creep": creep,
                          "rot_eq": n, "n_trials": params["n_trials"],
                          "study_detector": (window, turn_deg, creep) == (10.0, 180.0, 0.2)}), flush=True)
