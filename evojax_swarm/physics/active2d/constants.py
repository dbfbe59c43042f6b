"""Morphobot numbers from Ben Zion, Fersula, Bredeche & Dauchot (2023), SI units.

Sci. Robot. 8, eabo6140. Sources: Results ("The Morphobots", Table 1, "Collective
phototaxis") and Materials and Methods. Table 1 gives speeds in robot diameters per
second and kappa per diameter; both are converted here with ``d = 4.8 cm``.

The paper does not give the simulation's mobility, contact stiffness, noise
amplitudes or time step; the defaults for those live in :func:`make_params` and
are chosen (and documented there) for this integrator.
"""

from __future__ import annotations

import math

#: chassis diameter d of a Morphobot (exoskeleton), m
MORPHOBOT_DIAMETER = 0.048
MORPHOBOT_RADIUS = MORPHOBOT_DIAMETER / 2

#: nominal speeds, Table 1: 1.1 d/s (aligners, measured 5.2 cm/s), 1.0 d/s (fronters, 4.8 cm/s)
V0_ALIGNER = 1.1 * MORPHOBOT_DIAMETER
V0_FRONTER = 1.0 * MORPHOBOT_DIAMETER
#: the round number of the text, "v0 ~ 5 cm/s"
V0_MORPHOBOT = 0.05

#: alignment parameter, Table 1: +-0.3 / d (text: 0.06 cm^-1), 1/m
KAPPA_ALIGNER = 0.3 / MORPHOBOT_DIAMETER
KAPPA_FRONTER = -0.3 / MORPHOBOT_DIAMETER

#: run-and-tumble: mean run and tumble durations, pivot rate (45 deg/s), s and rad/s
TAU_RUN = 2.0
TAU_TUMBLE = 4.0
PIVOT_RATE = math.radians(45.0)
#: persistence time quoted by the paper for this run-and-tumble (its SM), s
TAU_PERSISTENCE_PAPER = 18.0

#: phototaxis arena: diameter D = 150 cm, lit spot diameter b = 36 cm (sigma = 6 %)
ARENA_DIAMETER = 1.5
SPOT_DIAMETER = 0.36
#: Kilobot infrared communication range, m
COMMUNICATION_RANGE = 0.07
