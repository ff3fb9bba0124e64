"""QNTRPO as a Stable-Baselines3 algorithm: sb3-contrib's TRPO with its policy step replaced by QNTRM.

``qntrpo.integrations.sb3.QNTRPO`` is sb3-contrib's :class:`~sb3_contrib.TRPO` (rollouts, GAE, the critic's Adam
epochs, logging, callbacks, ``save``/``load``, VecEnvs and ``VecNormalize``) whose ``train()`` takes the
policy step with :func:`qntrpo.algos.qntrpo.qntrpo_step`, the same function our own engine calls, on the
rollout's surrogate problem. So sb3-contrib's TRPO and this class differ in the policy step only.
Install with ``pip install 'qntrpo[sb3]'``::

    from qntrpo.integrations.sb3 import QNTRPO

    model = QNTRPO("MlpPolicy", "Hopper-v5", verbose=1)  # preset="paper" for the paper's step
    model.learn(1_000_000)

Every QNTRM setting is a keyword argument named as in :class:`qntrpo.QNTRPOConfig`, with the library's
default (the measured best step, the same as ``qntrpo train`` and ``qntrpo.QNTRPO`` take), or the paper's
with ``preset="paper"``; ``hyperparams/qntrpo.yml`` holds rl-zoo's tuned engine settings. The damping of
the metric is TRPO's ``cg_damping`` and its CG iterations TRPO's ``cg_max_steps``. The KL is measured as
sb3-contrib measures it (per action dimension for Box actions), as the library's defaults measure it. A
``VecNormalize`` around the env learns its observation statistics once per rollout, as the engine's do
(``obs_norm_update="rollout"``; ``"step"`` for VecNormalize's own timing). The solver's diagnostics are
logged under ``train/`` (``inner_accepted``, ``bfgs_updates``, ``steps_qn``, ``steps_dogleg``, ``steps_gd``,
``final_radius``, ``kl_divergence``).
"""

from __future__ import annotations

import base64
import copy
import dataclasses
import functools
import importlib
import inspect
import io
import pathlib
import pickle
import warnings
import zipfile
import zlib
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch
from gymnasium import spaces
from sb3_contrib import TRPO
from stable_baselines3.common.distributions import (
    CategoricalDistribution,
    DiagGaussianDistribution,
    Distribution,
    kl_divergence,
)
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import is_image_space, preprocess_obs
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.save_util import open_path
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, MlpExtractor
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn
from torch.func import functional_call
from torch.nn import functional as F

from ..algos.qntrpo import QNTRPO_STEP_SETTINGS, QNTRMDetails, QNTRPOConfig, qntrpo_step
from ..engine.objective import Surrogate
from ..errors import CheckpointError, ConfigError
from ..io import JSONError, read_json
from ..policy.envs import check_env_id
from ..policy.fisher import ACTIVATIONS, mlp_fisher
from ..policy.policies import cnn
from ..policy.spaces import ImagePart, channels_last, is_image
from ..settings.presets import resolve
from ..settings.retired import RETIRED, retired_message, retired_settings


class ImageEncoder(BaseFeaturesExtractor):
    """The engine's convolutional encoder (:func:`qntrpo.policy.policies.cnn`) as an SB3 features extractor, in
    float32: SB3's Nature-CNN from 36 pixels a side, one layer of 16 3×3 filters below, where SB3's own
    ``NatureCNN`` cannot read the image (MinAtar's 10×10 planes). SB3 hands over its own images (``uint8``
    with bounds 0–255) channels first and scaled to [0, 1] (``VecTransposeImage``, ``preprocess_obs``);
    other planes, such as MinAtar's ``bool`` ones, come as the env stores them, read as the engine reads
    them (height × width × channels unless the first axis is the short one; ``uint8`` ones scaled by
    1/255 here). Pass it as
    ``policy_kwargs=image_policy_kwargs()`` with ``CnnPolicy``."""

    def __init__(self, observation_space: spaces.Box):
        if not is_image(observation_space):
            raise ConfigError(
                f"ImageEncoder reads a 3-D uint8 or bool Box, not {observation_space}: "
                "use MlpPolicy or MultiInputPolicy"
            )
        shape = tuple(int(n) for n in observation_space.shape)
        last = False if is_image_space(observation_space) else channels_last(shape)
        part = ImagePart(0, shape, last, 1.0)  # type: ignore[arg-type]  # a 3-D Box: three axes
        net, features = cnn(part)
        super().__init__(observation_space, features)
        self.channels_last = part.channels_last
        # SB3 scales only the uint8 images it recognises (bounds 0–255); the engine scales every uint8 image.
        self.scale = 1 / 255 if observation_space.dtype == np.uint8 and not is_image_space(observation_space) else 1.0
        self.cnn = net.float()

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        if self.channels_last:
            observations = observations.permute(0, 3, 1, 2)
        return self.cnn(observations * self.scale if self.scale != 1.0 else observations)


def image_policy_kwargs() -> dict[str, Any]:
    """``CnnPolicy``'s ``policy_kwargs`` for the engine's image policy: its encoder (:class:`ImageEncoder`), one
    for the actor and one for the critic, each followed by the engine's two tanh layers of 64."""
    return {
        "features_extractor_class": ImageEncoder,
        "share_features_extractor": False,
        "net_arch": {"pi": [64, 64], "vf": [64, 64]},
        "activation_fn": nn.Tanh,
    }


class _Distribution(nn.Module):
    """The policy's action distribution as a module's output, so that ``functional_call`` can evaluate it
    at any parameter vector without touching the policy's own parameters."""

    def __init__(self, policy: nn.Module):
        super().__init__()
        self.policy = policy

    def forward(self, obs: torch.Tensor) -> Distribution:
        return self.policy.get_distribution(obs)  # type: ignore[operator]


def _mlp_layout(policy: nn.Module, names: list[str]) -> tuple[list[tuple[int, int]], int | None, str] | None:
    """The actor of an SB3 MLP policy as :func:`~qntrpo.policy.fisher.mlp_fisher` takes it: the (weight, bias)
    positions in ``names`` of ``mlp_extractor.policy_net``'s linear layers and ``action_net``, log σ's
    position (None for a softmax) and the hidden activation. None where the analytic product does not
    apply (a features extractor with parameters, a state-dependent or squashed distribution, another
    activation, an actor parameter outside these layers, a policy or extractor class that may compute
    its distribution otherwise): such a policy keeps double back-propagation."""
    if not isinstance(policy, ActorCriticPolicy) or any(
        getattr(type(policy), method) is not getattr(ActorCriticPolicy, method)
        for method in ("get_distribution", "extract_features", "_get_action_dist_from_latent")
    ):
        return None
    if type(policy.pi_features_extractor) is not FlattenExtractor or type(policy.mlp_extractor) is not MlpExtractor:
        return None
    net, dist = policy.mlp_extractor.policy_net, policy.action_dist
    if (
        type(dist) not in (DiagGaussianDistribution, CategoricalDistribution)
        or type(policy.action_net) is not nn.Linear
    ):
        return None
    modules = list(net)  # MlpExtractor's: Linear, activation, Linear, activation, ...
    kinds = {ACTIVATIONS.get(type(m)) for m in modules[1::2]}
    if len(modules) % 2 or not all(type(m) is nn.Linear for m in modules[0::2]) or len(kinds) > 1:
        return None
    activation = kinds.pop() if kinds else "tanh"  # without a hidden layer the activation is never used
    if activation is None:
        return None
    linears = [f"mlp_extractor.policy_net.{i}" for i in range(0, len(modules), 2)]
    wanted = [(f"{prefix}.weight", f"{prefix}.bias") for prefix in [*linears, "action_net"]]
    std = "log_std" if isinstance(dist, DiagGaussianDistribution) else None
    if sorted([*(n for pair in wanted for n in pair), *([std] if std else [])]) != sorted(names):
        return None
    layers = [(names.index(w), names.index(b)) for w, b in wanted]
    return layers, (names.index(std) if std else None), activation


class _RolloutProblem(Surrogate):
    """The surrogate problem of one rollout for :func:`qntrpo_step`, on the flat vector θ of the actor's
    parameters (in float64 for the solver; the policy computes in its own dtype)."""

    def __init__(
        self,
        policy: nn.Module,
        names: list[str],
        obs: torch.Tensor,
        actions: torch.Tensor,
        old_log_prob: torch.Tensor,
        advantages: torch.Tensor,
        fisher_dtype: torch.dtype = torch.float32,
    ):
        self.module, self.names = _Distribution(policy), names
        self.fisher_dtype = fisher_dtype
        params = dict(policy.named_parameters())
        self.shapes = [params[n].shape for n in names]
        self.dtype = params[names[0]].dtype
        self.theta_old = torch.cat([params[n].detach().reshape(-1) for n in names]).to(torch.float64)
        self.obs, self.actions, self.old_log_prob, self.advantages = obs, actions, old_log_prob, advantages
        with torch.no_grad():
            self.old = self._distribution(self.theta_old, obs)
        self.n_fun = self.n_fvp = 0
        self.layout = _mlp_layout(policy, names)
        if self.layout is not None:  # the extractor has no parameters: its features are fixed
            assert isinstance(policy, ActorCriticPolicy)  # as _mlp_layout checked
            with torch.no_grad():
                prepared = preprocess_obs(obs, policy.observation_space, normalize_images=policy.normalize_images)
                self.features = policy.pi_features_extractor(prepared)
            # sb3-contrib averages a Gaussian's KL over the action dimensions too, where mlp_fisher sums them.
            std_index = self.layout[1]
            self.kl_dims = 1 if std_index is None else int(np.prod(self.shapes[std_index]))

    def _distribution(self, theta: torch.Tensor, obs: torch.Tensor) -> Distribution:
        pieces = theta.to(self.dtype).split([int(np.prod(s)) for s in self.shapes])
        params = {f"policy.{n}": p.view(s) for n, p, s in zip(self.names, pieces, self.shapes)}
        # SB3's policy returns one Distribution object that every call re-fills: a copy keeps this one.
        return copy.copy(functional_call(self.module, params, (obs,)))

    def _loss(self, theta: torch.Tensor) -> torch.Tensor:
        dist = self._distribution(theta, self.obs)
        ratio = torch.exp(dist.log_prob(self.actions) - self.old_log_prob)
        return -(ratio * self.advantages).mean()

    def kl(self, theta: torch.Tensor) -> float:
        """KL(π_old ‖ π_θ), averaged as sb3-contrib's TRPO averages it."""
        with torch.no_grad():
            return float(kl_divergence(self.old, self._distribution(theta, self.obs)).mean())

    def log_ratio(self, theta: torch.Tensor) -> torch.Tensor:
        """log π_θ(a_i|s_i) − log π_old(a_i|s_i) for every sample."""
        with torch.no_grad():
            return self._distribution(theta, self.obs).log_prob(self.actions) - self.old_log_prob

    def fisher_at(self, theta: torch.Tensor) -> Any:
        """v ↦ ∇²KL(π_θ ‖ π_θ')|θ'=θ · v. For an MLP policy, the Gauss-Newton product of
        :func:`~qntrpo.policy.fisher.mlp_fisher`: four matrix products per layer, in the engine's default
        ``fisher_precision`` (float32). For any other policy, double back-propagation
        (:meth:`autograd_fisher_at`). Both give the same Hessian."""
        if self.layout is not None:
            layers, std_index, activation = self.layout
            inner = mlp_fisher(theta, self.shapes, layers, std_index, self.features, self.fisher_dtype, activation)

            def analytic(v: torch.Tensor) -> torch.Tensor:
                self.n_fvp += 1
                return inner(v) / self.kl_dims

            return analytic
        return self.autograd_fisher_at(theta)

    def autograd_fisher_at(self, theta: torch.Tensor) -> Any:
        """v ↦ ∇²KL(π_θ ‖ π_θ')|θ'=θ · v by double back-propagation, from a graph built here at θ."""
        at = theta.detach().clone().requires_grad_(True)
        with torch.no_grad():
            fixed = self._distribution(theta, self.obs)
        (grad,) = torch.autograd.grad(
            kl_divergence(fixed, self._distribution(at, self.obs)).mean(), at, create_graph=True
        )

        def product(v: torch.Tensor) -> torch.Tensor:
            self.n_fvp += 1
            (hv,) = torch.autograd.grad(grad @ v.to(grad.dtype), at, retain_graph=True)
            return hv.to(torch.float64)

        return product


class RolloutMeanStd(RunningMeanStd):
    """VecNormalize's observation statistics, learning once per rollout (``obs_norm_update: rollout``).

    VecNormalize updates its running mean and variance at every step, so a rollout's observations are
    normalised by statistics that move within it, and its first steps by those of a handful of samples.
    The engine normalises a whole batch by the statistics from before it and then updates them with the
    batch (its first batch passes through unnormalised, clipped). These statistics do the same:
    :meth:`update` only keeps what VecNormalize gives it, and :meth:`end_rollout` (called at each rollout's
    end, before ``train()``) folds all of it in as one batch, by the parallel update SB3's own statistics
    use.
    """

    def __init__(self, shape: tuple[int, ...]):
        super().__init__(shape=shape)
        self.pending: list[np.ndarray] = []

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickled (a saved VecNormalize, a deep copy for an evaluation env) as SB3's own statistics, holding
        the mean, variance and count that normalise the present rollout, so that the file loads without
        qntrpo; what is pending belongs to a rollout not yet ended."""
        state = {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}
        return (RunningMeanStd, (1e-4, self.mean.shape), state)

    @classmethod
    def holding(cls, statistics: RunningMeanStd) -> RolloutMeanStd:
        """Statistics per rollout that start from what ``statistics`` has learned."""
        made = cls(statistics.mean.shape)
        made.mean, made.var, made.count = statistics.mean.copy(), statistics.var.copy(), statistics.count
        return made

    def update(self, arr: np.ndarray) -> None:
        self.pending.append(np.array(arr, dtype=np.float64).reshape(-1, *self.mean.shape))

    def end_rollout(self) -> None:
        if self.pending:
            super().update(np.concatenate(self.pending))
            self.pending = []

    def per_step(self) -> RunningMeanStd:
        """SB3's own statistics, learning at every step, holding everything these have been given."""
        self.end_rollout()
        made = RunningMeanStd(shape=self.mean.shape)
        made.mean, made.var, made.count = self.mean.copy(), self.var.copy(), self.count
        return made


OBS_NORM_UPDATES = ("rollout", "step")  # the class's default first


def _retime(vecnorm: VecNormalize | None, change: Callable[[RunningMeanStd], RunningMeanStd]) -> None:
    """Each set of observation statistics a VecNormalize learns while training (one per key of a Dict space)
    replaced by ``change`` of it; nothing where it does not normalise observations."""
    if vecnorm is None or not vecnorm.norm_obs:
        return
    if isinstance(vecnorm.obs_rms, dict):
        vecnorm.obs_rms = {key: change(stats) for key, stats in vecnorm.obs_rms.items()}
    else:
        vecnorm.obs_rms = change(vecnorm.obs_rms)


def statistics_per_rollout(vecnorm: VecNormalize | None) -> None:
    """Give ``vecnorm``'s observation statistics the engine's timing (:class:`RolloutMeanStd`, holding what they
    have learned); :func:`end_rollout` then folds each rollout in. For a VecNormalize that an SB3 algorithm
    other than :class:`QNTRPO` trains on (QNTRPO does both itself)."""
    _retime(vecnorm, lambda stats: stats if isinstance(stats, RolloutMeanStd) else RolloutMeanStd.holding(stats))


def statistics_per_step(vecnorm: VecNormalize | None) -> None:
    """Give ``vecnorm``'s observation statistics SB3's own timing again, holding everything they were given."""
    _retime(vecnorm, lambda stats: stats.per_step() if isinstance(stats, RolloutMeanStd) else stats)


def end_rollout(vecnorm: VecNormalize | None) -> None:
    """Fold a rollout's observations into ``vecnorm``'s statistics that learn per rollout, at its end."""

    def fold(stats: RunningMeanStd) -> RunningMeanStd:
        if isinstance(stats, RolloutMeanStd):
            stats.end_rollout()
        return stats

    _retime(vecnorm, fold)


def _check_obs_norm_update(value: Any) -> None:
    if value not in OBS_NORM_UPDATES:
        raise ConfigError(
            "qntrpo.integrations.sb3.QNTRPO: obs_norm_update must be 'rollout' (the observation statistics learn "
            f"once per rollout, as the engine's) or 'step' (at every step, VecNormalize's own), not {value!r}",
            ("obs_norm_update",),
        )


# ------------------------------------------------------------------------------------ loading a zip safely
# SB3's ``load`` cloudpickles back every ``:serialized:`` entry of a zip's ``data``, which runs whatever code
# the file's maker put there. QNTRPO.load (without trusted=True) reads those entries itself, with an
# unpickler that knows only the objects SB3 saves in them, and hands SB3 the results as custom_objects.
MAX_DATA_BYTES = 64 * 2**20  # a model's ``data`` (settings, spaces, the last observations): a few kB to MBs

# (module, name) as a pickle names them, and what the pickle may do with each: "call" it with the pickle's
# arguments (functions that rebuild arrays, dtypes, random generators and containers), "build" one empty
# and give it the pickle's state (spaces and schedules, whose constructors could be asked to allocate any
# size), give its instances a state ("state": arrays, random generators), or only "name" it (the classes a
# model is made of). A class is never given a state: that would change it for every model in the process.
_DATA_OBJECTS: dict[tuple[str, str], str] = {
    ("numpy", "dtype"): "call",
    ("numpy", "ndarray"): "state",
    **{(f"numpy.{core}.numeric", "_frombuffer"): "call" for core in ("_core", "core")},
    **{(f"numpy.{core}.multiarray", name): "call" for core in ("_core", "core") for name in ("_reconstruct", "scalar")},
    **{("numpy.random._pickle", f"__{kind}_ctor"): "call" for kind in ("generator", "bit_generator", "randomstate")},
    ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"): "call",
    ("numpy.random.bit_generator", "SeedSequence"): "state",
    ("numpy.random._generator", "Generator"): "state",
    ("numpy.random.mtrand", "RandomState"): "state",
    **{(f"numpy.random._{name.lower()}", name): "state" for name in ("PCG64", "MT19937", "Philox", "SFC64")},
    ("numpy.random._pcg64", "PCG64DXSM"): "state",
    ("collections", "deque"): "call",
    ("collections", "OrderedDict"): "call",
    **{
        (f"gymnasium.spaces.{module}", name): "build"
        for module, name in (
            ("box", "Box"),
            ("discrete", "Discrete"),
            ("multi_discrete", "MultiDiscrete"),
            ("multi_binary", "MultiBinary"),
            ("dict", "Dict"),
            ("tuple", "Tuple"),
        )
    },
    **{("stable_baselines3.common.utils", f"{kind}Schedule"): "build" for kind in ("Float", "Constant", "Linear")},
    **{
        ("stable_baselines3.common.policies", name): "name"
        for name in ("ActorCriticPolicy", "ActorCriticCnnPolicy", "MultiInputActorCriticPolicy")
    },
    **{
        ("stable_baselines3.common.torch_layers", name): "name"
        for name in ("FlattenExtractor", "NatureCNN", "CombinedExtractor")
    },
    **{("stable_baselines3.common.buffers", name): "name" for name in ("RolloutBuffer", "DictRolloutBuffer")},
    ("qntrpo.integrations.sb3", "ImageEncoder"): "name",
    **{
        ("torch.nn.modules.activation", name): "name"
        for name in ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Softplus", "Mish")
    },
    **{(f"torch.optim.{name.lower()}", name): "name" for name in ("Adam", "AdamW", "RMSprop", "SGD")},
}


# qntrpo's classes of :data:`_DATA_OBJECTS` under the module path a zip saved before they moved names them by
# (image_policy_kwargs' extractor was qntrpo.sb3.ImageEncoder): each is read as the class where it is now.
_RENAMED: dict[tuple[str, str], tuple[str, str]] = {
    ("qntrpo.sb3", "ImageEncoder"): ("qntrpo.integrations.sb3", "ImageEncoder"),
}


def _data_object(module: str, name: str) -> Any:
    """The object of an entry of :data:`_DATA_OBJECTS` (its modules are installed packages, never a file's)."""
    with warnings.catch_warnings():  # numpy 2 warns of numpy.core, the name numpy 1 pickled it under
        warnings.simplefilter("ignore", DeprecationWarning)
        return getattr(importlib.import_module(module), name)


@functools.cache
def _stateful_types() -> tuple[type, ...]:
    """The classes of :data:`_DATA_OBJECTS` whose instances a pickle may give a state."""
    found = []
    for (module, name), role in _DATA_OBJECTS.items():
        if role in ("call", "build", "state"):
            try:
                value = _data_object(module, name)
            except (ImportError, AttributeError):  # a name of another numpy version
                continue
            if isinstance(value, type):
                found.append(value)
    return tuple(found)


class _NotData(pickle.UnpicklingError):
    """A pickle asked for something beyond :data:`_DATA_OBJECTS`; the message says what."""


def _qualified(target: Any) -> str:
    named = target if isinstance(target, type) or callable(target) else type(target)
    return f"{getattr(named, '__module__', '?')}.{getattr(named, '__qualname__', type(named).__qualname__)}"


_PICKLE_STEPS: dict[int, Callable[[Any], None]] = dict(pickle._Unpickler.dispatch)  # opcode → the plain step


class _DataUnpickler(pickle._Unpickler):
    """An unpickler of the objects SB3 saves in a model's ``data`` and nothing else (:data:`_DATA_OBJECTS`),
    as ``torch.load(weights_only=True)`` is one of tensors: any other global is refused before it is looked
    up, a call, a build or a state only where the table allows it, and never the state of a class. It
    imports no module a file names: the table's are numpy's, gymnasium's, Stable-Baselines3's, torch's and
    qntrpo's."""

    dispatch: ClassVar[dict[int, Callable[..., None]]] = dict(_PICKLE_STEPS)
    stack: list[Any]  # pickle._Unpickler's, set as it loads

    def __init__(self, data: bytes):
        super().__init__(io.BytesIO(data))
        self.roles: dict[int, str] = {}  # id of each object the pickle looked up → its role

    def find_class(self, module: str, name: str) -> Any:
        module, name = _RENAMED.get((module, name), (module, name))
        role = _DATA_OBJECTS.get((module, name))
        if role is None:
            raise _NotData(f"use {module}.{name}")
        found = _data_object(module, name)
        self.roles[id(found)] = role
        return found

    def _allow(self, target: Any, roles: tuple[str, ...], doing: str) -> None:
        if self.roles.get(id(target)) not in roles:
            raise _NotData(f"{doing} {_qualified(target)}")

    def load_reduce(self) -> None:
        self._allow(self.stack[-2], ("call",), "call")
        _PICKLE_STEPS[pickle.REDUCE[0]](self)

    def load_newobj(self) -> None:
        self._allow(self.stack[-2], ("call", "build"), "build")
        _PICKLE_STEPS[pickle.NEWOBJ[0]](self)

    def load_newobj_ex(self) -> None:
        self._allow(self.stack[-3], ("call", "build"), "build")
        _PICKLE_STEPS[pickle.NEWOBJ_EX[0]](self)

    def load_build(self) -> None:
        target = self.stack[-2]
        if isinstance(target, type) or not isinstance(target, _stateful_types()):
            raise _NotData(f"set the state of {_qualified(target)}")
        _PICKLE_STEPS[pickle.BUILD[0]](self)

    def load_inst(self) -> None:  # pickle protocols 0 and 1 build objects so; SB3 writes neither
        raise _NotData("build an object by an instruction of pickle protocol 0 or 1")

    dispatch[pickle.REDUCE[0]] = load_reduce
    dispatch[pickle.NEWOBJ[0]] = load_newobj
    dispatch[pickle.NEWOBJ_EX[0]] = load_newobj_ex
    dispatch[pickle.BUILD[0]] = load_build
    dispatch[pickle.INST[0]] = load_inst
    dispatch[pickle.OBJ[0]] = load_inst


def _safe_objects(raw: bytes, where: str, given: dict[str, Any]) -> dict[str, Any]:
    """SB3 ``custom_objects`` for every ``:serialized:`` entry of the zip ``raw``'s ``data`` that ``given``
    does not replace, read by :class:`_DataUnpickler`; an entry it refuses is refused in one line naming it
    and ``trusted=True``. ``where`` names the file in messages. Nothing where ``raw`` is no zip or has no
    ``data``: SB3 refuses those itself."""
    refuse = f"load it with trusted=True only if you trust {where}"
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            if "data" not in archive.namelist():
                return {}
            size = archive.getinfo("data").file_size
            if size > MAX_DATA_BYTES:
                raise CheckpointError(
                    f"cannot load {where}: its data entry is {size} bytes, more than the {MAX_DATA_BYTES} a "
                    f"model's settings take; {refuse}"
                )
            text = archive.read("data")
    except zipfile.BadZipFile:
        return {}
    except (RuntimeError, NotImplementedError, EOFError, zlib.error, OSError) as exc:  # encrypted, odd, torn
        raise CheckpointError(
            f"cannot load {where}: its data entry cannot be read ({type(exc).__name__}: {exc}); "
            "use a zip that qntrpo.integrations.sb3.QNTRPO.save wrote"
        ) from None
    try:
        data = read_json(text, f"{where}'s data entry", MAX_DATA_BYTES)
    except JSONError as exc:
        raise CheckpointError(f"cannot load {where}: its data entry {exc.problem}; {refuse}") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"cannot load {where}: its data entry is not a JSON object; {refuse}")
    # SB3 never saves the env; one named in the data would be made (and its module imported) by SB3's load.
    objects: dict[str, Any] = {"env": None} if "env" in data else {}
    for key, item in data.items():
        if key in given or not (isinstance(item, dict) and ":serialized:" in item):
            continue
        try:
            pickled = base64.b64decode(str(item[":serialized:"]), validate=True)
            objects[key] = _DataUnpickler(pickled).load()
        except _NotData as exc:
            raise CheckpointError(
                f"cannot load {where}: its data entry {key!r} is a pickle that would {exc}, which is not one of "
                f"the objects SB3 saves (spaces, arrays, schedules, policy classes) and may run code; {refuse}"
            ) from None
        except Exception as exc:  # a damaged or crafted pickle: whatever the unpickler met, no code of the file
            raise CheckpointError(
                f"cannot load {where}: its data entry {key!r} is not a pickle qntrpo reads without running it "
                f"({type(exc).__name__}: {' '.join(str(exc).split())}); {refuse}"
            ) from None
    return objects


SelfQNTRPO = TypeVar("SelfQNTRPO", bound="QNTRPO")


class QNTRPO(TRPO):
    """sb3-contrib's TRPO with QNTRM as its policy step.

    Args:
        policy: as sb3-contrib's TRPO (``"MlpPolicy"``, ...).
        env: as sb3-contrib's TRPO.
        preset: where the QNTRM settings not given start: None (the library's defaults, those of
            :class:`qntrpo.QNTRPOConfig`) or ``"paper"`` (the paper's step; ``qntrpo presets`` lists it).
        obs_norm_update: when a ``VecNormalize`` around ``env`` learns its observation statistics.
            ``"rollout"`` (the default): once per rollout, from all of its observations, so that a rollout is
            normalised by the statistics from before it, as the engine normalises a batch
            (:class:`RolloutMeanStd`, set on the VecNormalize while ``learn`` runs, keeping what it had
            learned; SB3's own statistics after ``learn`` and in a saved VecNormalize). ``"step"``: at every
            step, VecNormalize's own timing, as sb3-contrib's TRPO learns. With rl-zoo's settings and a
            VecNormalize the default learns as the engine's QNTRPO does on Hopper-v5, Walker2d-v5 and
            HalfCheetah-v5, and ``"step"`` less on the first two (``docs/results/sb3-rollout-norm/``). Saved
            with the model; one saved before the setting existed trains on with ``"step"``.
        **kwargs: any QNTRM setting of :class:`qntrpo.QNTRPOConfig` (``QNTRPO_STEP_SETTINGS``:
            ``inner_iterations``, ``max_radius``, ``final_kl_limit``, ``inner_kl_limit``, ``ratio_limit``,
            ``guard_stop``, ...), and every argument of sb3-contrib's TRPO (``n_steps``, ``batch_size``, and
            ``cg_damping`` and ``cg_max_steps``, which are also QNTRM's metric damping and CG budget).
    """

    def __init__(
        self, policy: Any, env: Any, *, preset: str | None = None, obs_norm_update: str = "rollout", **kwargs: Any
    ):
        _check_obs_norm_update(obs_norm_update)
        # load() builds the model without setting it up, then restores what was saved over this: a model
        # saved before the setting existed learned its statistics at every step, and trains on so.
        self.obs_norm_update = obs_norm_update if kwargs.get("_init_setup_model", True) else "step"
        step = {name: kwargs.pop(name) for name in list(kwargs) if name in QNTRPO_STEP_SETTINGS or name in RETIRED}
        try:
            resolved = resolve(preset, "qntrpo", "any", step)
        except ConfigError as exc:
            raise ConfigError(f"qntrpo.integrations.sb3.QNTRPO: {exc}", exc.names) from None
        self.preset = preset
        self.qntrm_settings = {k: v for k, v in resolved.items() if k in QNTRPO_STEP_SETTINGS or k in RETIRED}
        trpo = inspect.signature(TRPO.__init__).parameters  # sb3-contrib's defaults, where the caller gives none
        damping = kwargs.get("cg_damping", trpo["cg_damping"].default)
        config = self._config(damping, kwargs.get("cg_max_steps", trpo["cg_max_steps"].default))  # bad input first
        self.qntrm_settings = {name: getattr(config, name) for name in QNTRPO_STEP_SETTINGS}  # every one, resolved
        if isinstance(env, str):  # a namespaced id (MinAtar/Breakout-v1) registers its package's envs first
            check_env_id(env)
        super().__init__(policy, env, **kwargs)

    def _setup_model(self) -> None:
        """sb3-contrib's, then the step's settings as the validated config ``train()`` uses (``__init__``
        checked them before SB3 built anything; ``load`` sets up here after restoring ``qntrm_settings``)."""
        super()._setup_model()
        _check_obs_norm_update(self.obs_norm_update)  # as load() restored it, or as given to load()
        # A model saved with a setting since retired (RETIRED) loads, predicts and evaluates; train() refuses.
        self.retired_settings = retired_settings(self.qntrm_settings)
        self.qntrm_config = self._config(self.cg_damping, self.cg_max_steps, retired="ignore")

    def _excluded_save_params(self) -> list[str]:  # both rebuilt from qntrm_settings on load
        return [*super()._excluded_save_params(), "qntrm_config", "retired_settings"]

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Any = None,
        include: Any = None,
    ) -> None:
        """SB3's ``save``. To a path (``"model"`` is ``model.zip``, as SB3 names it), the zip is written
        atomically, holding the folder it goes into locked for the write (:func:`qntrpo.io.save_bytes`): a
        folder a live run holds, in another process, is refused in one line, and nothing is written there."""
        if not isinstance(path, (str, pathlib.Path)):
            super().save(path, exclude, include)
            return
        from ..io import save_bytes

        target = pathlib.Path(path)
        if target.suffix == "":
            target = target.with_name(f"{target.name}.zip")
        buffer = io.BytesIO()
        super().save(buffer, exclude, include)
        save_bytes(target, buffer.getvalue())

    @classmethod
    def load(
        cls: type[SelfQNTRPO],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: Any = None,
        device: torch.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        *,
        trusted: bool = False,
        **kwargs: Any,
    ) -> SelfQNTRPO:
        """sb3-contrib's ``load``, which runs no code from the file unless ``trusted=True``.

        SB3 keeps what JSON cannot hold in the zip's ``data`` as cloudpickles and unpickles them as it loads,
        which runs whatever code the file's maker put there (its weights, ``policy.pth`` and the others, it
        reads with ``torch.load(weights_only=True)``). Unless ``trusted=True``, those entries are read here
        by an unpickler that knows only what SB3 saves in them (spaces, arrays, random generators, schedules
        and, by name, SB3's, torch's and qntrpo's policy, extractor, buffer, activation and optimizer
        classes), and a file with any other is refused in one line naming the entry (CheckpointError). A
        zip this class saved loads so; one whose policy is built of classes of your own, or one from
        someone you trust, needs ``trusted=True``. An env named in the data (SB3 saves none) is not made.
        The file is read once: what is checked is what loads. ``custom_objects`` replace entries as in SB3.
        """
        if trusted:
            return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        opened = open_path(path, "r", verbose=0, suffix="zip")  # as SB3 finds it: "model" is model.zip
        try:
            raw = opened.read()
        finally:
            if isinstance(path, (str, pathlib.Path)):
                opened.close()
        where = str(path) if isinstance(path, (str, pathlib.Path)) else "the file"
        given = dict(custom_objects or {})
        objects = {**_safe_objects(raw, where, given), **given}
        return super().load(io.BytesIO(raw), env, device, objects, print_system_info, force_reset, **kwargs)

    def _config(self, damping: float, cg_steps: int, retired: str = "refuse") -> QNTRPOConfig:
        values = {**self.qntrm_settings, "cg_damping": damping, "cg_iterations": cg_steps}
        try:
            config = QNTRPOConfig.from_dict(values, retired=retired)
        except ConfigError as exc:
            raise ConfigError(f"qntrpo.integrations.sb3.QNTRPO: {exc}", exc.names) from None
        assert isinstance(config, QNTRPOConfig)
        return config

    def _actor_parameters(self) -> list[str]:
        """The parameters of the action distribution (sb3-contrib's rule: all but the value function's and the
        critic's own features extractor's, whose gradients sb3-contrib finds to be None)."""
        return [
            name
            for name, p in self.policy.named_parameters()
            if "value" not in name and not name.startswith("vf_features_extractor.") and p.requires_grad
        ]

    def _refuse_retired(self) -> None:
        if self.retired_settings:
            named = retired_message(self.retired_settings)
            raise ConfigError(f"qntrpo.integrations.sb3.QNTRPO: cannot train this model on: {named}")

    def learn(self, *args: Any, **kwargs: Any) -> QNTRPO:
        """sb3-contrib's ``learn``, refused before its first rollout where the model holds a retired setting.
        Its VecNormalize learns its statistics per rollout while it learns, and at every step again after
        (SB3's own statistics, holding all it was given), so that stepping it outside ``learn`` updates them."""
        self._refuse_retired()
        try:
            return super().learn(*args, **kwargs)
        finally:
            statistics_per_step(self.get_vec_normalize_env())

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        """sb3-contrib's, after giving a VecNormalize around the env the statistics ``obs_norm_update`` asks
        for, holding what its own have learned: before the first reset, whose observations they take too."""
        retime = statistics_per_rollout if self.obs_norm_update == "rollout" else statistics_per_step
        retime(self.get_vec_normalize_env())
        return super()._setup_learn(*args, **kwargs)

    def collect_rollouts(self, *args: Any, **kwargs: Any) -> bool:
        """SB3's rollout, then its observations folded into statistics that learn per rollout."""
        collected = super().collect_rollouts(*args, **kwargs)
        end_rollout(self.get_vec_normalize_env())
        return bool(collected)

    def train(self) -> None:
        """One policy step by QNTRM on the rollout, then sb3-contrib's critic epochs."""
        self._refuse_retired()
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        config = self.qntrm_config
        names = self._actor_parameters()
        rollout = next(iter(self.rollout_buffer.get(batch_size=None)))
        every = self.sub_sampling_factor
        obs: Any = (  # a Dict observation space's rollout holds a tensor per key
            {key: value[::every] for key, value in rollout.observations.items()}
            if isinstance(rollout.observations, dict)
            else rollout.observations[::every]
        )
        actions = rollout.actions[::every]
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.long().flatten()
        advantages = rollout.advantages[::every]
        if self.normalize_advantage:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        problem = _RolloutProblem(self.policy, names, obs, actions, rollout.old_log_prob[::every], advantages)
        step = qntrpo_step(problem, config.qntrm_options(), **config.step_guards())
        with torch.no_grad():
            params = dict(self.policy.named_parameters())
            pieces = step.theta.split([params[n].numel() for n in names])
            for name, piece in zip(names, pieces):
                params[name].copy_(piece.view_as(params[name]).to(params[name].dtype))

        value_losses = []
        for _ in range(self.n_critic_updates):  # sb3-contrib's critic update, unchanged
            for data in self.rollout_buffer.get(self.batch_size):
                value_loss = F.mse_loss(data.returns, self.policy.predict_values(data.observations).flatten())
                value_losses.append(value_loss.item())
                self.policy.optimizer.zero_grad()
                value_loss.backward()
                for name, param in self.policy.named_parameters():
                    if name in names:
                        param.grad = None  # the actor moves only by the policy step
                self.policy.optimizer.step()

        self._n_updates += 1
        details: QNTRMDetails = step.details
        self.logger.record("train/policy_objective", step.surrogate_after)
        self.logger.record("train/kl_divergence_loss", step.kl)
        self.logger.record("train/value_loss", float(np.mean(value_losses)))
        self.logger.record(
            "train/explained_variance",
            float(explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())),
        )
        self.logger.record("train/is_line_search_success", float(step.accepted))
        for field in dataclasses.fields(details):
            value = getattr(details, field.name)
            if not isinstance(value, str):
                self.logger.record(f"train/{field.name}", value)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", torch.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
