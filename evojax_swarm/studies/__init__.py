"""Studies: one module per paper experiment, registered by name in ``STUDIES``.

A study declares, as data, the claims of its paper it tests (the paper's value and
spread, where it stands), the scenarios it runs, its replications, its
post-evaluation and the tables and figures it writes (:class:`~evojax_swarm.studies.base.Study`);
``evojax-swarm reproduce NAME`` runs it through the one run loop and writes
``fidelity.jsonl`` / ``fidelity.md`` (:mod:`evojax_swarm.studies.runner`).
"""

import importlib

from evojax_swarm.studies.base import STUDIES, Claim, Profile, Sample, Study, StudyContext, register_study

#: the study modules; each registers its studies on import
MODULES = (
    "ant_aggregation",
    "ant_aggregation_variants",
    "coordinated_motion",
    "hole_avoidance",
    "homing",
    "khepera_aggregation",
    "khepera_group_size",
    "khepera_noise_map",
    "khepera_noise_study",
    "khepera_obstacle_avoidance",
    "morphobots_calibration",
    "morphobots_evolved",
    "morphobots_phototaxis",
    "morphobots_scaling",
    "morphobots_social",
    "morphobots_transport",
    "morphobots_wall",
    "noisy_rosenbrock",
)

for _module in MODULES:
    importlib.import_module(f"evojax_swarm.studies.{_module}")

__all__ = ["STUDIES", "Claim", "Profile", "Sample", "Study", "StudyContext", "register_study", "MODULES"]
