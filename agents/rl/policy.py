"""Trained stable-baselines3 policies as agents: ``agents.make("sac", path=...)``.

``path`` is a training output directory (``model.zip`` + ``config.json``, as written by
``agents.rl.train``), a run directory of rl-baselines3-zoo (``LOG/ALGO/ENV_N/``, holding ``ENV.zip``
and ``ENV/config.yml``: a model ``python -m rl_zoo3.train`` trained on a recipe, evaluated inside the
same wrappers), or a model ``.zip`` with its ``.json`` config beside it (the shipped
checkpoints in ``agents/rl/checkpoints/``: ``<algo>-<env id>.zip`` and ``.json``). Without
``path``, the shipped checkpoint trained on CDRA-Track-v0 is used; a missing one raises
FileNotFoundError saying how to train it. A truncated or mismatched model or config raises
ValueError naming the file and what is wrong with it.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.rl.common import ALGOS, PolicyTransform, TrainConfig, algo_class, zoo_entry_config
from cdra_gym.physics import DEFAULT_ACCEL_LIMIT

CHECKPOINTS = Path(__file__).with_name("checkpoints")
SHIPPED_RECIPES = CHECKPOINTS / "recipes.yaml"
"""The recipes (earlier format, each algorithm its own MDP) the shipped checkpoints were trained with."""


def shipped_checkpoint(algo: str, env_id: str = "CDRA-Track-v0") -> Path:
    """Where the shipped checkpoint of ``algo`` trained on ``env_id`` lives (it may be absent)."""
    return CHECKPOINTS / f"{algo}-{env_id}.zip"


def resolve(path: Path | str) -> tuple[Path, Path]:
    """(model zip, config json) for a run directory or a model zip; FileNotFoundError if absent."""
    path = Path(path)
    if path.is_dir():
        model, config = path / "model.zip", path / "config.json"
    else:
        model = path if path.suffix == ".zip" else path.with_suffix(".zip")
        config = model.with_suffix(".json")
    for f in (model, config):
        if not f.exists():
            raise FileNotFoundError(f"no {f.name} at {f.parent}: train one with python -m agents.rl.train")
    return model, config


ZOO_ORDERED_DICT = "tag:yaml.org,2002:python/object/apply:collections.OrderedDict"
"""The tag rl-zoo's saved YAML (args.yml, config.yml) wraps its mappings in."""


def _read_zoo_yaml(path: Path) -> dict[str, Any]:
    """One of rl-zoo's saved YAML files, read safely: its OrderedDict tag becomes a dict, any other
    Python tag is an error."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_constructor(ZOO_ORDERED_DICT, lambda loader, node: dict(loader.construct_sequence(node, deep=True)[0]))
    try:
        data = yaml.load(path.read_text(), Loader=Loader)  # noqa: S506 (a SafeLoader with one extra constructor)
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: not an rl-zoo record ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not an rl-zoo record (a {type(data).__name__})")
    return data


def zoo_run(path: Path | str) -> tuple[Path, Path] | None:
    """(model zip, ENV/ folder) of an rl-zoo run directory, or None when ``path`` is not one."""
    path = Path(path)
    if not path.is_dir():
        return None
    for model in sorted(path.glob("*.zip")):
        saved = path / model.stem
        if (saved / "args.yml").is_file() and (saved / "config.yml").is_file():
            return model, saved
    return None


def zoo_config(path: Path | str) -> tuple[Path, dict[str, Any]]:
    """(model zip, meta as a config.json holds it) of an rl-zoo run directory: the algorithm and env
    from its args.yml, the hyperparameters, env arguments and wrappers from its config.yml (the env
    arguments of rl-zoo's --env-kwargs replace the recipe's, as rl-zoo does). ValueError for what
    the project cannot evaluate as trained (VecNormalize, frame stacking, another policy)."""
    found = zoo_run(path)
    if found is None:
        raise FileNotFoundError(f"{path} is not an rl-zoo run directory (ENV.zip beside ENV/args.yml and config.yml)")
    model, saved = found
    args = _read_zoo_yaml(saved / "args.yml")
    config = _read_zoo_yaml(saved / "config.yml")
    if args.get("env_kwargs"):
        config["env_kwargs"] = args["env_kwargs"]
    algo, env_id = str(args.get("algo")), str(args.get("env"))
    cfg, _ = zoo_entry_config(algo, env_id, config, f"{saved / 'config.yml'}")
    with zipfile.ZipFile(model) as z:
        data = json.loads(z.read("data"))
    return model, {
        "config": cfg.to_dict(),
        "seed": args.get("seed"),
        "num_timesteps": int(data.get("num_timesteps", 0)),
    }


CONFIG_KEYS = ("algo", "env_id", "env_kwargs", "transform", "n_envs", "hyperparams")
"""What a config.json's "config" holds (TrainConfig.to_dict); env_kwargs carries the action mode."""


def read_config(path: Path) -> dict[str, Any]:
    """The JSON config beside a model; ValueError naming the file when it does not parse or lacks
    a key of CONFIG_KEYS."""
    try:
        meta = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{path}: unreadable config JSON ({exc})") from exc
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        raise ValueError(f"{path}: no training config in it (expected an object with a 'config' entry)")
    missing = [k for k in CONFIG_KEYS if k not in meta["config"]]
    if missing:
        raise ValueError(f"{path}: the config lacks {', '.join(missing)}")
    return meta


def load_model(algo: str, path: Path):
    """The SB3 model of ``algo`` in the zip at ``path``; ValueError naming the file when it is not
    a zip (e.g. truncated) or not an SB3 model of that algorithm."""

    try:  # a truncated zip may still open, on the directory of the torch zip nested in it
        with zipfile.ZipFile(path) as z:
            names, bad = z.namelist(), z.testzip()
    except (OSError, EOFError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not a zip file (truncated or not an SB3 model: {exc})") from exc
    if bad is not None or "data" not in names:
        what = f"entry {bad} is corrupt" if bad is not None else "no 'data' entry"
        raise ValueError(f"{path}: not a zip file of an SB3 model (truncated or foreign: {what})")
    try:
        return algo_class(algo).load(path, device="cpu")
    except Exception as exc:  # SB3 raises AssertionError, KeyError, TypeError, ... on a foreign zip
        raise ValueError(f"{path}: not a loadable {algo} model ({type(exc).__name__}: {exc})") from exc


def policy_observation_shape(cfg: TrainConfig) -> tuple[int, ...]:
    """The shape of the observation the network of ``cfg`` takes."""
    if cfg.transform is not None:
        return cfg.transform.obs(np.zeros(cfg.transform.env_obs_dim, np.float32)).shape
    import cdra_gym  # noqa: F401  (registers the envs)

    env = gym.make(cfg.env_id, **cfg.env_kwargs)
    try:
        chain = cfg.observation_chain(env)
        return (chain[-1] if chain else env).observation_space.shape
    finally:
        env.close()


def check_spaces(model, cfg: TrainConfig, model_path: Path, config_path: Path) -> None:
    """ValueError when the model's observation or action space is not the one its config gives."""
    want_obs = policy_observation_shape(cfg)
    got_obs = getattr(model.observation_space, "shape", None)
    if got_obs != want_obs:
        what = (
            f"preview_length {cfg.transform.preview_length}, drop {list(cfg.transform.drop)}, "
            f"prev_action {cfg.transform.prev_action}"
            if cfg.transform is not None
            else f"env_kwargs {cfg.env_kwargs}, wrappers {[w for w, _ in cfg.wrappers]}"
        )
        raise ValueError(
            f"{model_path} takes observations of shape {got_obs}, but its config {config_path} gives {want_obs} ({what})"
        )
    got_act = getattr(model.action_space, "shape", None)
    if got_act != (3,):
        raise ValueError(f"{model_path} acts with shape {got_act}, the env's actions have shape (3,) ({config_path})")


class SB3Agent:
    """A trained SB3 policy behind the Agent interface, acting deterministically.

    The observation passes through the same wrappers as in training (the recipe's
    ``cdra_gym.wrappers``; for a config of the earlier format, its PolicyTransform), so the policy
    runs on the plain registered envs.

    Args:
        algo: "ppo", "sac" or "td3".
        path: a training run directory or a model zip (see the module docstring).
        name: the agent's name in tables (default: algo).

    Raises:
        FileNotFoundError: the model zip or its JSON config is absent.
        ValueError: naming the file, when the zip is truncated or not an SB3 model of ``algo``, the
            config does not parse, lacks keys or names another algorithm, or the model's
            observation or action space is not the one the config gives.
    """

    def __init__(self, algo: str, path: Path | str, name: str | None = None) -> None:
        import torch

        torch.set_num_threads(1)
        if zoo_run(path) is not None:
            model_path, meta = zoo_config(path)
            config_path = Path(path)
        else:
            model_path, config_path = resolve(path)
            meta = read_config(config_path)
        try:
            self.cfg = TrainConfig.from_dict(meta["config"])
        except (AttributeError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{config_path}: not a training config ({type(exc).__name__}: {exc})") from exc
        if self.cfg.algo != algo:
            raise ValueError(f"{config_path} says algo {self.cfg.algo!r} but {algo!r} was asked for ({model_path})")
        self.meta = meta
        self.name = name or algo
        self.path = model_path
        self.transform: PolicyTransform | None = self.cfg.transform
        self._chain: list[gym.ObservationWrapper] = []
        self.model = load_model(algo, model_path)
        check_spaces(self.model, self.cfg, model_path, config_path)
        self.training_steps = int(meta.get("num_timesteps", 0))
        self.training_wall_time_s = float(meta.get("wall_time_s", 0.0))
        self._prev = np.zeros(3, np.float32)
        self._held: np.ndarray | None = None
        self._held_for = 0
        self.action_mode: str = self.cfg.env_kwargs.get("action_mode", "rate")
        """The env action mode the policy was trained in (and must be evaluated in)."""
        self.action_kwargs: dict[str, Any] = {"action_mode": self.action_mode}
        """The env arguments that define the action as in training: pass them to gym.make."""
        if self.action_mode == "acceleration":
            self.action_kwargs["accel_limit"] = float(self.cfg.env_kwargs.get("accel_limit", DEFAULT_ACCEL_LIMIT))

    def reset(self, env: gym.Env) -> None:
        """Check that the env matches the training setting (observation layout, action mode)."""
        base = env.unwrapped
        want_mode = self.action_mode
        if getattr(base, "action_mode", want_mode) != want_mode:
            raise ValueError(f"{self.name} was trained with action_mode={want_mode!r}, env has {base.action_mode!r}")
        limit = self.action_kwargs.get("accel_limit")
        if limit is not None and getattr(base, "accel_limit", limit) != limit:
            raise ValueError(f"{self.name} was trained with accel_limit={limit!r}, env has {base.accel_limit!r}")
        if self.transform is not None:
            expected = (self.transform.env_obs_dim,)
            if env.observation_space.shape != expected:
                raise ValueError(
                    f"{self.name} expects observations of shape {expected} (preview_length "
                    f"{self.transform.preview_length}), env gives {env.observation_space.shape}"
                )
        else:
            self._chain = self.cfg.observation_chain(env)  # ValueError when a wrapper does not fit the env
            shape = (self._chain[-1] if self._chain else env).observation_space.shape
            if shape != self.model.observation_space.shape:
                raise ValueError(
                    f"{self.name} takes observations of shape {self.model.observation_space.shape}, the env inside "
                    f"its wrappers gives {shape}"
                )
        self._prev = np.zeros(3, np.float32)
        self._held, self._held_for = None, 0

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The policy's action; with an action_repeat > 1 a new one every action_repeat calls, as in
        training, and the held one in between."""
        if self.transform is None:
            for w in self._chain:
                obs = w.observation(obs)
            action, _ = self.model.predict(obs, deterministic=True)
            return np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        if self._held is not None and self._held_for < self.transform.action_repeat:
            self._held_for += 1
            return self._held.copy()
        action, _ = self.model.predict(self.transform.obs(obs, self._prev), deterministic=True)
        self._prev = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        self._held, self._held_for = self.transform.action(action), 1
        return self._held.copy()


def _make(algo: str, path: Path | str | None, label: str | None) -> SB3Agent:
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; valid: {', '.join(ALGOS)}")
    if path is None:
        path = shipped_checkpoint(algo)
        if not path.exists():
            raise FileNotFoundError(
                f"no shipped {algo} checkpoint at {path}; pass path=<run dir> or train one with "
                f"python -m agents.rl.train --algo {algo} --env CDRA-Track-v0 --timesteps N --out DIR"
            )
    agent = SB3Agent(algo, path, label)
    if agent.cfg.residual is not None:
        raise ValueError(
            f"{path} holds a residual policy (a correction of {agent.cfg.residual.get('base')!r}), not a plain {algo} "
            f"one: evaluate it with agents.make('residual-{algo}', path=...)"
        )
    return agent


def make_ppo(path: Path | str | None = None, label: str | None = None) -> SB3Agent:
    """The PPO agent from ``path`` (default: the shipped CDRA-Track-v0 checkpoint)."""
    return _make("ppo", path, label)


def make_sac(path: Path | str | None = None, label: str | None = None) -> SB3Agent:
    """The SAC agent from ``path`` (default: the shipped CDRA-Track-v0 checkpoint)."""
    return _make("sac", path, label)


def make_td3(path: Path | str | None = None, label: str | None = None) -> SB3Agent:
    """The TD3 agent from ``path`` (default: the shipped CDRA-Track-v0 checkpoint)."""
    return _make("td3", path, label)
