"""What training and evaluation share: the recipes, the training env and what stands between the
env and the network, so that a loaded policy sees exactly what it was trained on.

The RL track's recipes are ``agents/rl/hyperparams/{ppo,sac,td3}.yml``, in rl-baselines3-zoo's own
format (one file per algorithm, keyed by env id): the MDP is the registered env with the entry's
``env_kwargs`` and the public wrappers of its ``env_wrapper`` (``cdra_gym.wrappers``), the same for
every algorithm. ``agents/rl/hyperparams/residual-sac.yml`` holds the residual learner's recipes
(``agents.rl.residual``): the same MDP, with the base controller's action under the policy's
correction (``RESIDUAL_WRAPPER``, first in its ``env_wrapper``). Files in the earlier format (env id, then algorithm, with a ``transform`` section:
the sweeps' base files and the shipped checkpoints' configs) are still read, with their
``PolicyTransform``."""

from __future__ import annotations

import ast
import inspect
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cdra_gym.envs.cdra_env import OBS_GROUPS, observation_layout
from cdra_gym.physics import pulley_targets

HYPERPARAMS = Path(__file__).with_name("hyperparams")
"""The directory of the RL track's recipes, one rl-zoo file per algorithm (``recipe_file``)."""
ALGOS = ("ppo", "sac", "td3")
"""The stable-baselines3 algorithms of the RL track (the pure learners)."""
RESIDUAL_LEARNERS: dict[str, str] = {"residual-sac": "sac"}
"""Residual learners (a correction on top of a base controller, ``agents.rl.residual``) -> their
SB3 algorithm; each has its recipe file ``agents/rl/hyperparams/<name>.yml``."""
LEARNERS = (*ALGOS, *RESIDUAL_LEARNERS)
"""Everything ``agents.rl.train --algo`` trains: the algorithms and the residual learners."""
RESIDUAL_WRAPPER = "agents.rl.residual.ResidualAction"
"""How a recipe's ``env_wrapper`` names the residual wrapper (rl-zoo imports it by this path); it
comes first, so that the base controller sees the env's raw observation."""
RL_MSE_TARGET = 1e-3
"""Issue target: the best RL baseline reaches MSE <= 1e-3 m^2 on both paper tasks at the quick budget."""

_ACTIVATIONS = ("relu", "tanh", "elu", "leaky_relu")


_VELOCITY_GROUPS = ("pulley_speeds", "joint_speeds")


@dataclass(frozen=True)
class PolicyTransform:
    """Fixed scaling and selection between the env and the policy network (no running statistics
    to save): the policy input is the env observation with the ``drop`` groups left out, the error
    and preview entries times ``error_gain`` and the speeds times ``velocity_gain``."""

    error_gain: float = 1.0
    """Multiplies the tracking error and preview entries of the observation (1/m)."""
    action_scale: float = 1.0
    """Multiplies the network's action in [-1, 1] before it reaches the env (dimensionless)."""
    preview_length: int = 10
    """The env's preview_length the policy was trained with (sets the observation layout)."""
    drop: tuple[str, ...] = ()
    """Observation groups (names from OBS_GROUPS) the policy does not see."""
    velocity_gain: float = 1.0
    """Multiplies the pulley and joint speeds (s/rad)."""
    unreached_weight: float = 0.0
    """Training only: a reward penalty per rad of commanded pulley angle that the pulley did not
    reach within the step (position mode; the pulleys move at most pulley_rate_limit per step, so
    without it every command beyond reach has the same effect and the critic sees no gradient)."""
    action_repeat: int = 1
    """Env steps (5 ms each) that each policy action is held for: the policy decides every
    action_repeat steps."""
    prev_action: bool = False
    """Append the policy's previous action (network units, zeros after a reset) to its input, so
    that the reward's action-change term depends only on what the policy sees."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.error_gain) and self.error_gain > 0):
            raise ValueError(f"error_gain must be finite and > 0, got {self.error_gain!r}")
        if not (0 < self.action_scale <= 1):
            raise ValueError(f"action_scale must be in (0, 1], got {self.action_scale!r}")
        if int(self.action_repeat) != self.action_repeat or self.action_repeat < 1:
            raise ValueError(f"action_repeat must be a positive integer, got {self.action_repeat!r}")
        if not (np.isfinite(self.unreached_weight) and self.unreached_weight >= 0):
            raise ValueError(f"unreached_weight must be finite and >= 0, got {self.unreached_weight!r}")
        if not (np.isfinite(self.velocity_gain) and self.velocity_gain > 0):
            raise ValueError(f"velocity_gain must be finite and > 0, got {self.velocity_gain!r}")
        object.__setattr__(self, "drop", tuple(self.drop))  # a YAML or JSON list becomes a tuple
        unknown = [g for g in self.drop if g not in OBS_GROUPS]
        if unknown:
            raise ValueError(f"unknown observation groups in drop: {unknown}; valid: {', '.join(OBS_GROUPS)}")
        if len(set(self.drop)) == len(OBS_GROUPS):
            raise ValueError("drop leaves the policy no observation")

    @property
    def error_slice(self) -> slice:
        """Observation entries holding the error and the preview (both in m relative to the ee)."""
        layout = observation_layout(self.preview_length)
        return slice(layout["error"].start, layout["preview"].stop)

    @property
    def env_obs_dim(self) -> int:
        """Length of the env observation this transform takes."""
        return observation_layout(self.preview_length)[OBS_GROUPS[-1]].stop

    def _keep(self) -> np.ndarray:
        layout = observation_layout(self.preview_length)
        keep = np.ones(self.env_obs_dim, dtype=bool)
        for g in self.drop:
            keep[layout[g]] = False
        return keep

    def obs(self, obs: np.ndarray, prev_action: np.ndarray | None = None) -> np.ndarray:
        """The env observation as the network sees it (float32); ``prev_action`` is the network's
        previous action, used when the transform has ``prev_action`` (None: zeros)."""
        out = np.array(obs, dtype=np.float32, copy=True)
        if out.shape[-1] != self.env_obs_dim:
            raise ValueError(
                f"expected observations of length {self.env_obs_dim} (preview_length {self.preview_length}), "
                f"got shape {out.shape}"
            )
        out[..., self.error_slice] *= self.error_gain
        if self.velocity_gain != 1.0:
            layout = observation_layout(self.preview_length)
            for g in _VELOCITY_GROUPS:
                out[..., layout[g]] *= self.velocity_gain
        if self.drop:
            out = out[..., self._keep()]
        if self.prev_action:
            prev = np.zeros(out.shape[:-1] + (3,), np.float32) if prev_action is None else prev_action
            out = np.concatenate([out, np.clip(np.asarray(prev, np.float32), -1.0, 1.0)], axis=-1)
        return out

    def action(self, action: np.ndarray) -> np.ndarray:
        """The network's action as the env receives it."""
        return np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0) * np.float32(self.action_scale)


class TransformWrapper(gym.Wrapper):
    """Applies a PolicyTransform to an env for training (observation space bounds scaled too)."""

    def __init__(self, env: gym.Env, transform: PolicyTransform) -> None:
        super().__init__(env)
        self.transform = transform
        low = transform.obs(env.observation_space.low, -np.ones(3))
        high = transform.obs(env.observation_space.high, np.ones(3))
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = env.action_space
        self._prev = np.zeros(3, np.float32)

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._prev = np.zeros(3, np.float32)
        return self.transform.obs(obs, self._prev), info

    def step(self, action: np.ndarray):
        self._prev = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        env_action = self.transform.action(action)
        reward = 0.0
        for _ in range(self.transform.action_repeat):
            obs, r, terminated, truncated, info = self.env.step(env_action)
            reward += float(r)
            if terminated or truncated:
                break
        w = self.transform.unreached_weight
        base = self.env.unwrapped
        if w > 0 and getattr(base, "action_mode", None) == "position":
            command = pulley_targets(env_action, "position", info["pulley_angles"], np.zeros(3), base.params)
            unreached = float(np.abs(command - info["pulley_angles"]).sum())
            info = {**info, "reward_unreached": -w * unreached}
            reward -= w * unreached
        return self.transform.obs(obs, self._prev), reward, terminated, truncated, info


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines one training run (written beside the model as config.json)."""

    algo: str
    env_id: str
    env_kwargs: dict[str, Any]
    transform: PolicyTransform | None
    """The earlier format's fixed scaling between env and network; None for the track's recipes,
    whose observation passes through ``wrappers`` only."""
    n_envs: int
    hyperparams: dict[str, Any]
    """Keyword arguments of the stable-baselines3 class, as in the YAML (activation by name)."""
    wrappers: tuple[tuple[str, dict[str, Any]], ...] = ()
    """The recipe's ``env_wrapper``: (import path in ``cdra_gym.wrappers.WRAPPERS``, or
    ``RESIDUAL_WRAPPER`` first; keyword arguments), innermost first."""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["transform"] = None if self.transform is None else asdict(self.transform)
        d["wrappers"] = [[path, dict(kw)] for path, kw in self.wrappers]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        tf = d["transform"]
        return cls(
            algo=d["algo"],
            env_id=d["env_id"],
            env_kwargs=dict(d["env_kwargs"]),
            transform=None if tf is None else PolicyTransform(**tf),
            n_envs=int(d["n_envs"]),
            hyperparams=dict(d["hyperparams"]),
            wrappers=tuple((str(p), dict(kw)) for p, kw in d.get("wrappers") or ()),
        )

    def wrap(self, env: gym.Env) -> gym.Env:
        """``env`` inside the config's wrappers (innermost first)."""
        for path, kwargs in self.wrappers:
            env = _wrapper_class(path)(env, **kwargs)
        return env

    @property
    def residual(self) -> dict[str, Any] | None:
        """The keyword arguments of the residual wrapper (base, scale), None for a pure learner."""
        return next((dict(kw) for path, kw in self.wrappers if path == RESIDUAL_WRAPPER), None)

    def observation_chain(self, env: gym.Env) -> list[gym.ObservationWrapper]:
        """The config's observation wrappers built around ``env``, innermost first: applying each
        one's ``observation`` in turn gives what the network sees (for one observation or a batch).
        The residual wrapper, innermost and leaving the observation as it is, is not built."""
        chain: list[gym.ObservationWrapper] = []
        wrapped = env
        for path, kwargs in self.wrappers:
            if path != RESIDUAL_WRAPPER:
                wrapped = _wrapper_class(path)(wrapped, **kwargs)
        while isinstance(wrapped, gym.ObservationWrapper):
            chain.insert(0, wrapped)
            wrapped = wrapped.env
        return chain

    def mdp(self) -> dict[str, Any]:
        """What defines the MDP the policy learns: the env id, its arguments and the wrappers."""
        return {"env_id": self.env_id, "env_kwargs": self.env_kwargs, "wrappers": self.to_dict()["wrappers"]}


def learner_algo(learner: str) -> str:
    """The SB3 algorithm of a learner of ``LEARNERS`` (``residual-sac``: ``sac``); ValueError for
    another name."""
    if learner in ALGOS:
        return learner
    if learner in RESIDUAL_LEARNERS:
        return RESIDUAL_LEARNERS[learner]
    raise ValueError(f"unknown algo {learner!r}; valid: {', '.join(LEARNERS)}")


def algo_class(algo: str) -> type:
    """The stable-baselines3 class of ``algo`` (one of ALGOS)."""
    from stable_baselines3 import PPO, SAC, TD3

    classes = {"ppo": PPO, "sac": SAC, "td3": TD3}
    if algo not in classes:
        raise ValueError(f"unknown algo {algo!r}; valid: {', '.join(ALGOS)}")
    return classes[algo]


@dataclass(frozen=True)
class Recipe:
    """A complete training recipe (rl-baselines3-zoo's hyperparameter entries): the config, the
    number of env steps to train for and the seed."""

    config: TrainConfig
    n_timesteps: int
    seed: int


def recipe_file(algo: str) -> Path:
    """The rl-zoo recipe file of ``algo``, one of ``LEARNERS`` (``agents/rl/hyperparams/<algo>.yml``)."""
    learner_algo(algo)  # ValueError for an unknown algo
    return HYPERPARAMS / f"{algo}.yml"


def load_config(
    algo: str, env_id: str, path: Path | str | None = None, overrides: dict[str, Any] | None = None
) -> TrainConfig:
    """The training configuration of ``algo`` on ``env_id`` from its recipe file (safe_load only).

    ``algo`` is one of ``LEARNERS``: a residual learner's config has its SB3 algorithm and the
    residual wrapper (ValueError without it). ``path`` None reads ``recipe_file(algo)``; a file in
    the earlier nested format (env id, then
    algorithm) is read as that format. ``overrides`` replaces top-level SB3 keywords (e.g.
    ``{"learning_starts": 100}`` in tests). Unknown env ids, algorithms or keywords raise ValueError
    naming them. The entry's ``n_timesteps`` and ``seed`` are not part of the config (see
    ``load_recipe``).
    """
    return _load_entry(algo, env_id, path, overrides)[0]


def load_recipe(
    algo: str, env_id: str, path: Path | str | None = None, overrides: dict[str, Any] | None = None
) -> Recipe:
    """The complete recipe of ``algo`` on ``env_id``: ``load_config`` plus the entry's
    ``n_timesteps`` and seed (rl-zoo recipes carry none: 0; ValueError when an entry of the
    earlier format lacks either)."""
    cfg, n_timesteps, seed = _load_entry(algo, env_id, path, overrides)
    missing = [k for k, v in (("n_timesteps", n_timesteps), ("seed", seed)) if v is None]
    where = path or recipe_file(algo)
    if missing:
        raise ValueError(f"{where}: {env_id}.{algo} has no {' or '.join(missing)}: not a complete recipe")
    if n_timesteps < 1:
        raise ValueError(f"{where}: {env_id}.{algo}.n_timesteps must be >= 1, got {n_timesteps}")
    return Recipe(cfg, n_timesteps, seed)


def _read_yaml(path: Path | str) -> dict[str, Any]:
    import yaml

    with open(path) as f:
        data = yaml.safe_load(f)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of env ids, got {type(data).__name__}")
    return {k: v for k, v in data.items() if not str(k).startswith("_")}


def _is_nested(envs: dict[str, Any]) -> bool:
    """Whether a recipe file is in the earlier format (env id -> algorithm -> keywords)."""
    return any(isinstance(v, dict) and any(isinstance(v.get(a), dict) for a in ALGOS) for v in envs.values())


_ZOO_UNSUPPORTED = ("normalize", "frame_stack", "callback", "vec_env_wrapper", "normalize_kwargs")
"""rl-zoo keys the project's trainer does not implement (a recipe holding one is refused)."""


def _load_entry(
    algo: str, env_id: str, path: Path | str | None, overrides: dict[str, Any] | None
) -> tuple[TrainConfig, int | None, int | None]:
    """(config, n_timesteps or None, seed or None) of one entry of a recipe file."""
    path = recipe_file(algo) if path is None else Path(path)
    sb3_algo = learner_algo(algo)
    envs = _read_yaml(path)
    if env_id not in envs:
        raise ValueError(f"{path}: no hyperparameters for env {env_id!r}; have {', '.join(sorted(envs))}")
    if _is_nested(envs):
        if algo != sb3_algo:
            raise ValueError(f"{path}: {algo} has recipes in rl-zoo's format only")
        return _load_nested(algo, env_id, path, envs[env_id], overrides)
    where = f"{path}: {env_id}"
    cfg, n_timesteps = zoo_entry_config(sb3_algo, env_id, {**envs[env_id], **(overrides or {})}, where)
    if algo in RESIDUAL_LEARNERS and cfg.residual is None:
        raise ValueError(f"{where}: {algo} needs {RESIDUAL_WRAPPER} first in its env_wrapper")
    return cfg, n_timesteps, 0


def zoo_entry_config(algo: str, env_id: str, entry: dict[str, Any], where: str) -> tuple[TrainConfig, int | None]:
    """(config, n_timesteps or None) of one rl-zoo hyperparameter entry of ``algo`` on ``env_id``
    (a recipe file's, or the ``config.yml`` rl-zoo saves beside a model); ValueError naming
    ``where`` and the key for what the project cannot honour."""
    hp = dict(entry)
    bad = [k for k in _ZOO_UNSUPPORTED if hp.get(k)]
    if bad:
        raise ValueError(f"{where} uses rl-zoo keys the project's trainer does not implement: {bad}")
    for key in _ZOO_UNSUPPORTED:  # present but off (normalize: false, as rl-zoo may save it)
        hp.pop(key, None)
    policy = hp.pop("policy", "MlpPolicy")
    if policy != "MlpPolicy":
        raise ValueError(f"{where}: policy must be MlpPolicy, got {policy!r}")
    n_timesteps = hp.pop("n_timesteps", None)
    n_timesteps = None if n_timesteps is None else int(float(n_timesteps))
    n_envs = int(hp.pop("n_envs", 1))
    if n_envs < 1:
        raise ValueError(f"{where}: n_envs must be >= 1, got {n_envs}")
    env_kwargs = dict(hp.pop("env_kwargs", None) or {})
    wrappers = _wrappers(hp.pop("env_wrapper", None), where)
    noise_type, noise_std = hp.pop("noise_type", None), hp.pop("noise_std", None)
    if noise_type is not None:
        if noise_type != "normal" or noise_std is None:
            raise ValueError(f"{where}: only noise_type 'normal' with a noise_std is supported")
        hp["action_noise_std"] = float(noise_std)
    pk = hp.get("policy_kwargs")
    if isinstance(pk, str):
        try:
            hp["policy_kwargs"] = parse_policy_kwargs(pk)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    elif pk is not None and not isinstance(pk, dict):
        raise ValueError(f"{where}: policy_kwargs must be a mapping or rl-zoo's dict(...) text, got {pk!r}")
    _check_sb3_keys(algo, hp, where)
    return TrainConfig(algo, env_id, env_kwargs, None, n_envs, hp, wrappers), n_timesteps


def parse_policy_kwargs(text: str) -> dict[str, Any]:
    """rl-zoo's string form of ``policy_kwargs`` (``dict(net_arch=[64, 64], activation_fn=nn.ReLU)``)
    read without eval: literals, and ``nn.<Name>`` for the activation, given by name (``relu``).
    ValueError for anything else."""
    names = {"ReLU": "relu", "Tanh": "tanh", "ELU": "elu", "LeakyReLU": "leaky_relu"}
    try:
        node = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as exc:
        raise ValueError(f"policy_kwargs {text!r} does not parse ({exc.msg})") from None
    if not (
        isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args
    ):
        raise ValueError(f"policy_kwargs {text!r} is not dict(key=value, ...)")
    out: dict[str, Any] = {}
    for kw in node.keywords:
        v = kw.value
        if isinstance(v, ast.Attribute) and isinstance(v.value, ast.Name) and v.value.id == "nn" and v.attr in names:
            out[kw.arg] = names[v.attr]
            continue
        try:
            out[kw.arg] = ast.literal_eval(v)
        except ValueError:
            raise ValueError(
                f"policy_kwargs {text!r}: {kw.arg} is neither a literal nor nn.{'/'.join(names)}"
            ) from None
    return out


def _wrapper_class(path: str) -> type[gym.Wrapper]:
    """The wrapper a recipe names: one of ``cdra_gym.wrappers.WRAPPERS`` or ``RESIDUAL_WRAPPER``;
    ValueError naming the valid ones."""
    from cdra_gym.wrappers import wrapper_class

    if path == RESIDUAL_WRAPPER:
        from agents.rl.residual import ResidualAction

        return ResidualAction
    try:
        return wrapper_class(path)
    except ValueError as exc:
        raise ValueError(f"{exc}, or {RESIDUAL_WRAPPER} (first)") from None


def _wrappers(spec: Any, where: str) -> tuple[tuple[str, dict[str, Any]], ...]:
    """An rl-zoo ``env_wrapper`` (a name, or a list of names and {name: kwargs}) as (name, kwargs);
    the residual wrapper may only come first."""
    if spec is None:
        return ()
    items = spec if isinstance(spec, list) else [spec]
    out = []
    for item in items:
        if isinstance(item, str):
            name, kwargs = item, {}
        elif isinstance(item, dict) and len(item) == 1:
            name, kwargs = next(iter(item.items()))
            kwargs = dict(kwargs or {})
        else:
            raise ValueError(f"{where}: env_wrapper entries are names or {{name: kwargs}}, got {item!r}")
        try:
            _wrapper_class(name)
        except ValueError as exc:
            raise ValueError(f"{where}: env_wrapper: {exc}") from None
        if name == RESIDUAL_WRAPPER and out:
            raise ValueError(f"{where}: env_wrapper: {RESIDUAL_WRAPPER} must come first (its base reads the raw env)")
        out.append((name, kwargs))
    return tuple(out)


def _check_sb3_keys(algo: str, hp: dict[str, Any], where: str) -> None:
    allowed = set(inspect.signature(algo_class(algo).__init__).parameters) - {"self", "env", "policy"}
    allowed |= {"action_noise_std"}
    unknown = sorted(set(hp) - allowed)
    if unknown:
        raise ValueError(f"{where} has unknown keys {unknown}")
    pk = hp.get("policy_kwargs") or {}
    act = pk.get("activation_fn")
    if act is not None and act not in _ACTIVATIONS:
        raise ValueError(f"{where}: activation_fn must be one of {_ACTIVATIONS}, got {act!r}")


def _load_nested(
    algo: str, env_id: str, path: Path, section: dict[str, Any], overrides: dict[str, Any] | None
) -> tuple[TrainConfig, int | None, int | None]:
    """An entry of the earlier format: env id -> algorithm, with ``env_kwargs`` and ``transform``
    sections that an algorithm's own entries override key by key."""
    if algo not in section:
        raise ValueError(
            f"{path}: no {algo!r} section under {env_id!r}; have {', '.join(k for k in section if k in ALGOS)}"
        )
    hp = dict(section[algo])
    hp.update(overrides or {})
    algo_env_kwargs = hp.pop("env_kwargs", None) or {}
    algo_transform = hp.pop("transform", None) or {}
    n_timesteps, seed = hp.pop("n_timesteps", None), hp.pop("seed", None)
    n_timesteps = None if n_timesteps is None else int(n_timesteps)
    seed = None if seed is None else int(seed)
    n_envs = int(hp.pop("n_envs", 1))
    if n_envs < 1:
        raise ValueError(f"{path}: {env_id}.{algo}.n_envs must be >= 1, got {n_envs}")
    _check_sb3_keys(algo, hp, f"{path}: {env_id}.{algo}")
    env_kwargs = {**(section.get("env_kwargs") or {}), **algo_env_kwargs}
    tf = {**(section.get("transform") or {}), **algo_transform}
    transform = PolicyTransform(**tf, preview_length=int(env_kwargs.get("preview_length", 10)))
    return TrainConfig(algo, env_id, env_kwargs, transform, n_envs, hp), n_timesteps, seed


def sb3_kwargs(cfg: TrainConfig, n_actions: int = 3) -> dict[str, Any]:
    """The config's hyperparameters as stable-baselines3 constructor keywords (objects built)."""
    import torch.nn as nn
    from stable_baselines3.common.noise import NormalActionNoise

    kw = json.loads(json.dumps(cfg.hyperparams))  # deep copy
    pk = kw.get("policy_kwargs")
    if pk and "activation_fn" in pk:
        pk["activation_fn"] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}[
            pk["activation_fn"]
        ]
    std = kw.pop("action_noise_std", None)
    if std:
        kw["action_noise"] = NormalActionNoise(np.zeros(n_actions), np.full(n_actions, float(std)))
    return kw


def make_train_env(cfg: TrainConfig, seed: int, monitor_dir: Path | None = None):
    """A seeded VecEnv of ``cfg.n_envs`` envs of the config's MDP: for the track's recipes the
    batched plant (``cdra_gym.envs.sb3.CDRAVecEnv``, arm i seeded seed + i as SB3's
    ``make_vec_env`` seeds env i) inside the recipe's wrappers (a residual recipe's base controllers
    in ``agents.rl.residual.VecResidualAction``, arm by arm), with SB3's ``VecMonitor``; for the
    earlier format, SB3's ``make_vec_env`` of the wrapped envs (DummyVecEnv: the machine has 2 cores)."""
    from stable_baselines3.common.env_util import make_vec_env

    import cdra_gym  # noqa: F401  (registers the envs)

    if cfg.transform is not None:
        return make_vec_env(
            cfg.env_id,
            n_envs=cfg.n_envs,
            seed=seed,
            env_kwargs=cfg.env_kwargs,
            monitor_dir=None if monitor_dir is None else str(monitor_dir),
            wrapper_class=TransformWrapper,
            wrapper_kwargs={"transform": cfg.transform},
            monitor_kwargs={"info_keywords": ()},
        )
    from stable_baselines3.common.vec_env import VecMonitor

    from cdra_gym.envs.sb3 import CDRAVecEnv

    venv = CDRAVecEnv(cfg.env_id, cfg.n_envs, seed=seed, info_keys=("tracking_error",), **cfg.env_kwargs)
    if cfg.residual is not None:
        from agents.rl.residual import VecResidualAction

        venv = VecResidualAction(venv, **cfg.residual)
    if cfg.wrappers:
        venv = _vec_observation_wrappers()(venv, cfg)
    filename = None
    if monitor_dir is not None:
        monitor_dir.mkdir(parents=True, exist_ok=True)
        filename = str(monitor_dir / "monitor")
    return VecMonitor(venv, filename=filename)


def _vec_observation_wrappers() -> type:
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class VecObservationWrappers(VecEnvWrapper):
        """A config's observation wrappers (``cdra_gym.wrappers``) applied to a whole batch: each
        wrapper's ``observation`` on every arm's observation, the terminal ones too."""

        def __init__(self, venv, cfg: TrainConfig) -> None:
            self._chain = cfg.observation_chain(gym.make(cfg.env_id, **cfg.env_kwargs))
            space = self._chain[-1].observation_space if self._chain else venv.observation_space
            super().__init__(venv, observation_space=space)

        def _obs(self, obs: np.ndarray) -> np.ndarray:
            for w in self._chain:
                obs = w.observation(obs)
            return obs

        def reset(self) -> np.ndarray:
            return self._obs(self.venv.reset())

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            for info in infos:
                if "terminal_observation" in info:
                    info["terminal_observation"] = self._obs(info["terminal_observation"])
            return self._obs(obs), rewards, dones, infos

    return VecObservationWrappers
