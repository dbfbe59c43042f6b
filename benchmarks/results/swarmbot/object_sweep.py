"""Table V sweep over the object's mass and friction on the committed best controller (object_sweep in
evojax_swarm/studies/coordinated_motion.py): python benchmarks/results/swarmbot/object_sweep.py OUT MASSES FRICTIONS"""
import sys, numpy as np
from pathlib import Path
from evojax_swarm import experiment
from evojax_swarm.config import load
from evojax_swarm.studies import coordinated_motion as cm
out = Path(sys.argv[1]); out.mkdir(parents=True, exist_ok=True)
masses = [float(x) for x in sys.argv[2].split(",")]; frictions = [float(x) for x in sys.argv[3].split(",")]
params = load("coordinated_motion_generalization")["experiment"]
base = experiment.build(load("coordinated_motion")).task
theta = np.load("benchmarks/results/swarmbot/best_controller.npy")
cm.object_sweep(out, base, theta, "square 4, + object", params["conditions"]["square 4, + object"], masses, frictions,
                params["n_trials"], params["n_steps"], params["trial_seed"], resume=True)
