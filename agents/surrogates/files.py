"""The surrogate file format: a torch ``state_dict`` (``.pt``) and JSON metadata beside it (``.json``:
architecture, scalings, the ArmParams the model was fitted on, signal definitions, metrics and the
SHA-256 of the ``.pt``). ``save_surrogate`` writes both, ``load_surrogate`` checks both. It is the
contract between the system identification (which writes) and the controllers (which read)."""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.surrogates.chain import ChainSurrogate
from agents.surrogates.deadband import DeadbandSurrogate
from agents.surrogates.models import DynamicSurrogate, StaticSurrogate
from cdra_gym import jsonio
from cdra_gym.physics import ArmParams

FORMAT = "cdra-gym surrogate v1"
MODELS_DIR = Path(__file__).resolve().parent / "models"
DEFAULT_FILES = {
    "static": MODELS_DIR / "static.pt",
    "dynamic": MODELS_DIR / "dynamic.pt",
    "deadband": MODELS_DIR / "deadband-horizontal.pt",
    "chain": MODELS_DIR / "chain-horizontal.pt",
}
"""The shipped default surrogates, reproduced by ``python -m agents.sysid`` (static and dynamic in
the paper's world, deadband and chain in the horizontal one, ``--params '{"gravity": 0}'``)."""

SIGNALS = {
    "u": "pulley angles C, B, A (rad) after the control step: the commanded angles after the plant's "
    "range and rate limits (ArmState.pulley_angles), sampled every control_dt",
    "y": "end-effector x, y (m) at the same instant as u (ArmState.ee_pos)",
    "dt": "control_dt of arm_params (s)",
}

Surrogate = StaticSurrogate | DynamicSurrogate | DeadbandSurrogate | ChainSurrogate
"""A surrogate of any kind, as ``load_surrogate`` returns it."""
_CLASSES: dict[str, type] = {
    "static": StaticSurrogate,
    "dynamic": DynamicSurrogate,
    "deadband": DeadbandSurrogate,
    "chain": ChainSurrogate,
}


def _paths(path: str | Path) -> tuple[Path, Path]:
    p = Path(path)
    if p.suffix in (".pt", ".json"):
        p = p.with_suffix("")
    return p.with_suffix(".pt"), p.with_suffix(".json")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_surrogate(model: Surrogate, path: str | Path, metadata: dict[str, Any]) -> None:
    """Write ``model`` as ``<path>.pt`` (torch state_dict, float64) and ``<path>.json``.

    ``metadata`` must hold ``arm_params`` (the ArmParams dict the model was fitted on); anything
    else in it (metrics, dataset, seed, git revision) is stored as given. The JSON adds the format,
    kind, architecture, signal definitions and the SHA-256 of the ``.pt``.
    """
    import torch

    if not isinstance(model, tuple(_CLASSES.values())):
        raise ValueError(f"model must be one of {sorted(_CLASSES)} surrogates, got {type(model).__name__}")
    if "arm_params" not in metadata:
        raise ValueError("metadata must hold 'arm_params' (the ArmParams dict the model was fitted on)")
    ArmParams.from_any(metadata["arm_params"])  # validates the field names and values
    pt, js = _paths(path)
    pt.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: torch.as_tensor(np.ascontiguousarray(v), dtype=torch.float64) for k, v in model.state_dict().items()}
    torch.save(sd, pt)
    meta = {
        **metadata,
        "format": FORMAT,
        "kind": model.kind,
        "architecture": model.architecture(),
        "signals": SIGNALS,
        "state_dict_file": pt.name,
        "state_dict_sha256": _sha256(pt),
    }
    js.write_text(jsonio.dumps(meta, indent=1) + "\n")
    model.metadata = meta


def load_surrogate(
    path: str | Path | None = None, kind: str | None = "static", params: ArmParams | None = None
) -> Surrogate:
    """Load a surrogate saved by ``save_surrogate``; None loads the shipped default of ``kind``.
    ``kind`` None takes the kind the file's metadata states (the shipped static one without a path).

    Raises FileNotFoundError for a missing ``.pt`` or ``.json`` and ValueError for a corrupt or
    mismatched file (bad JSON, other format or kind, a ``.pt`` whose hash or tensors do not match
    the metadata), each naming the file. If ``params`` differ from the ArmParams the model was
    fitted on, warns (``UserWarning``) naming the differing fields.
    """
    if kind is not None and kind not in _CLASSES:
        raise ValueError(f"kind must be one of {sorted(_CLASSES)} or None, got {kind!r}")
    pt, js = _paths(DEFAULT_FILES[kind or "static"] if path is None else path)
    for f in (js, pt):
        if not f.is_file():
            raise FileNotFoundError(f"surrogate file {f} does not exist")
    try:
        meta = json.loads(js.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"surrogate metadata {js} is not valid JSON: {e}") from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ValueError(f"surrogate metadata {js} has format {got!r}, expected {FORMAT!r}")
    if kind is None and meta.get("kind") in _CLASSES:
        kind = meta["kind"]
    if meta.get("kind") != kind:
        raise ValueError(f"surrogate {js} is a {meta.get('kind')!r} model, but kind={kind!r} was asked for")
    for key in ("architecture", "arm_params", "state_dict_sha256"):
        if key not in meta:
            raise ValueError(f"surrogate metadata {js} lacks {key!r}")
    if _sha256(pt) != meta["state_dict_sha256"]:
        raise ValueError(f"surrogate weights {pt} do not match their metadata {js.name} (SHA-256 differs)")
    import torch

    try:
        sd = torch.load(pt, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a corrupt archive
        raise ValueError(f"surrogate weights {pt} cannot be read: {e}") from e
    if not isinstance(sd, Mapping):
        raise ValueError(f"surrogate weights {pt} are not a state_dict")
    try:
        arrays = {k: v.detach().cpu().numpy() for k, v in sd.items()}
        model = _CLASSES[kind].from_state_dict(arrays, meta)
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise ValueError(f"surrogate weights {pt} do not fit the architecture in {js.name}: {e}") from e
    try:
        fitted = ArmParams.from_any(meta["arm_params"])
    except ValueError as e:
        raise ValueError(f"surrogate metadata {js} has invalid arm_params: {e}") from e
    if params is not None:
        check_params(fitted, ArmParams.from_any(params), str(js))
    return model


def fitted_params(surrogate: Any) -> ArmParams | None:
    """The ArmParams a surrogate was fitted on (its metadata), or None when it does not say."""
    meta = getattr(surrogate, "metadata", None)
    if not isinstance(meta, dict) or "arm_params" not in meta:
        return None
    return ArmParams.from_any(meta["arm_params"])


def check_params(fitted: ArmParams, used: ArmParams, where: str) -> list[str]:
    """Warn when ``used`` differs from the ArmParams a surrogate was ``fitted`` on; the differing
    field names are returned and named in the warning."""
    a, b = fitted.to_dict(), used.to_dict()
    diff = [k for k in a if not math.isclose(float(a[k]), float(b[k]), rel_tol=1e-12, abs_tol=0.0)]
    if diff:
        detail = ", ".join(f"{k}: fitted {a[k]!r}, plant {b[k]!r}" for k in diff)
        warnings.warn(f"surrogate {where} was fitted on other ArmParams than the plant ({detail})", stacklevel=3)
    return diff
