"""System identification of the plant (the paper's sections 2.2-2.3, carried further).

``python -m agents.sysid --out DIR`` runs it all (``cli``: the flags, ``pipeline``: the named stages
it runs); the pieces:

* ``data``: linear-chirp excitation and the recorded datasets (``.npz`` with metadata);
* ``lm``: Levenberg-Marquardt (``torch-levenberg-marquardt`` with a closed-form Jacobian) and Adam;
* ``static``: the paper's 3-H-2 tanh nets with mapminmax, random splits, Table 2's metrics;
* ``dynamic``: the NARX surrogate trained in free run;
* ``deadband``, ``chain``: the state-space surrogates, by free run and by least squares;
* ``predictability``: the plant's own replays with input noise;
* ``replay``: the rhombus and circle open loop through the plant and both surrogates;
* ``figures``: the run's figures (its pages are rendered by ``benchmarks.reports.sysid``).
"""

from agents.sysid.data import ChirpConfig, Dataset, generate
from agents.sysid.metrics import fit_metrics

__all__ = ["ChirpConfig", "Dataset", "fit_metrics", "generate"]
