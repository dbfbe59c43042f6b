"""Evolving homing behaviour (Floreano & Mondada 1996; seed 000, "Evolving homing
behavior"): a Khepera with a simulated battery, a charging nest under a light source and
a hidden layer, evolved on board for 240 generations (10 days), 102 parameters (real-to-real
encoding). Fitness ``Phi = V (1 - i)`` accumulated over the robot's life and normalized over
the maximal number (150) of control loops; the battery appears nowhere in it.

Not built yet (issue 22): the task (battery, nest, light and floor sensors) does not exist.
The claims are declared so that the fidelity table lists them as "not run".
"""

from __future__ import annotations

from evojax_swarm.studies.base import Claim, Study, register_study

CLAIMS = (
    Claim(id="000.homing_recharges",
          statement="Evolved robots reach the nest before the battery runs out, recharge, turn on the spot and "
                    "leave the nest",
          source="W6 'Evolving homing behavior' (battery energy and wheel activations: battery recharging vs "
                 "motion patterns)",
          quantity="share of the post-evaluated best's episodes in which it recharges at the nest before its "
                   "battery is empty (> 0.5)",
          test="greater", threshold=0.5),
    Claim(id="000.homing_longer_life",
          statement="The number of control loops per evaluation span grows during evolution (life is extended "
                    "by recharging, with no battery term in the fitness)",
          source="W6 'Evolving homing behavior' (evolution of # control loops per evaluation span)",
          quantity="mean control loops per evaluation span over the last 10 of 240 generations, over the first 10 "
                   "(> 1)",
          test="greater", threshold=1.0),
)  # fmt: skip

STUDY = register_study(Study(
    name="homing",
    seed="000",
    title="Floreano & Mondada's homing: battery, charging nest, 102 parameters, 240 generations",
    paper="Swarm Intelligence lecture W6 (seed 000); Floreano & Mondada 1996",
    claims=CLAIMS,
    scenarios=(),
    replications="-",
    post_evaluation="-",
    outputs=(),
    profiles={},
    run=None,
    measure=None,
    not_built="homing is not built yet (issue 22)",
))  # fmt: skip
