"""The paper's figures that the code and the pages compare against: its tasks, its tracking MSEs
(section 3) and its Table 2 (the static surrogates). One home, imported by the agents and the
benchmarks."""

from __future__ import annotations

from cdra_gym.envs.presets import env_id
from cdra_gym.tasks import PAPER_TASKS
from cdra_gym.tasks import TASKS as _ALL_TASKS

TASKS: dict[str, str] = {name: env_id(_ALL_TASKS[name].title) for name in PAPER_TASKS}
"""The paper's two tracking tasks (section 3.1) and the ids they are registered under."""

TRACKING_MSE: dict[str, float] = {"rhombus": 1e-4, "circle": 4.99e-5}
"""The paper's tracking MSEs, m^2 (section 3; its "10e-5" for the rhombus read as 1e-4), obtained
by its MPC with the network as the plant."""

TABLE2: dict[str, dict[str, tuple[float, float, float, float]]] = {
    # experiment -> part -> (MSE, std of the squared errors, R, CI_s = R^2)
    "static-h10-70/15/15": {
        "train": (1.77553e-3, 7.9617e-04, 0.998903, 0.997807),
        "validation": (1.82997e-3, 0.0017, 0.998893, 0.997787),
        "test": (1.78486e-3, 0.0017, 0.998896, 0.997793),
    },
    "static-h20-80/10/10": {
        "train": (4.56565e-4, 3.7767e-04, 0.999720, 0.999440),
        "validation": (4.23544e-4, 0.0010, 0.999728, 0.999456),
        "test": (6.12947e-4, 0.0012, 0.999620, 0.999240),
    },
    "static-h20-70/15/15": {
        "train": (2.59517e-4, 3.0439e-04, 0.999840, 0.999680),
        "validation": (2.49828e-4, 6.4528e-04, 0.999848, 0.999696),
        "test": (3.00858e-4, 7.0812e-04, 0.999810, 0.999620),
    },
}
"""The paper's Table 2: its three static-surrogate experiments (hidden neurons, division)."""

TABLE2_MPC_NETWORK = "static-h20-70/15/15"
"""The experiment of Table 2 whose network the paper's MPC used (experiment 3)."""
