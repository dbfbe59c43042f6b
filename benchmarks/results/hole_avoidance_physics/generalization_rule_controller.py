"""§4's generalization conditions (scenarios/hole_avoidance_generalization.toml) on the physics holes, run on
the CPU with the best controller of the committed rule-model evolution (hole_avoidance_h100/best_controller.npy,
evolved on geometric holes: it coordinates but does not avoid holes), until the physics evolution (GPU) gives
its own. The study's own code (studies.hole_avoidance.generalize); writes generalization.{jsonl,md,png} and
generalization_paths.npz into the folder given (default: this one's generalization_rule_controller/)."""
import os, sys, numpy as np
from evojax_swarm import experiment
from evojax_swarm.config import load
from evojax_swarm.studies import hole_avoidance as study

here = os.path.dirname(os.path.abspath(__file__))
out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(here, "generalization_rule_controller")
os.makedirs(out, exist_ok=True)
theta = np.load(os.path.join(here, "..", "hole_avoidance_h100", "best_controller.npy"))
task = experiment.build(load("hole_avoidance")).task  # the default profile: physics holes, fall by height
params = load("hole_avoidance_generalization")["experiment"]
study.generalize(out, task, theta, params["conditions"], list(params["run"]), params["n_trials"],
                 params["e2_steps"], params["trial_seed"], resume=True)
