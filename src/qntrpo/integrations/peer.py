"""The peer TRPO: sb3-contrib's TRPO driven through qntrpo's run-directory format.

Defaults are rl-baselines3-zoo's tuned TRPO hyperparameters for the MuJoCo tasks (``hyperparams/trpo.yml``,
shared by Hopper, Walker2d, HalfCheetah, Ant and Humanoid): 2 envs, n_steps 1024 per env, minibatch 128
for the critic, γ 0.99, λ 0.95, CG 25 steps with damping 0.1, 20 critic updates at learning rate 1e-3,
observation and reward normalisation (VecNormalize); HalfCheetah uses target_kl 0.04, the others SB3's
default 0.01. For envs the zoo does not tune, the same values apply.

The run directory has the same layout as a qntrpo run: ``config.json``, ``progress.csv`` (one row per
rollout: env steps, batch-mean training return, wall time, the policy step's KL, entropy and, for
sb3-qntrpo, inner-step kinds in the engine's columns (:func:`step_columns`), and every ``eval_every``
iterations a deterministic evaluation), ``checkpoints/`` and, when finished, ``model.zip`` + ``model-vecnormalize.pkl``.
``--resume`` continues from the newest checkpoint. Run as ``python -m qntrpo.integrations.peer``.

SB3's ``model.zip`` holds cloudpickled objects and the VecNormalize statistics are a pickle: loading either
runs whatever code its maker put in. So they are loaded only from runs made on this machine; a run unpacked
from an archive (``qntrpo unpack`` marks its files, :meth:`~qntrpo.run.RunDirectory.is_trusted`) is
neither evaluated nor resumed, and is refused in one line (:func:`check_loadable`). Its report reads the
packed ``eval.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..algos import PEERS
from ..algos.qntrpo import QNTRPO_STEP_SETTINGS, QNTRMDetails, QNTRPOConfig
from ..errors import ConfigError, flag
from ..io import read_json
from ..settings.presets import PRESETS, ZOO_TRPO_MUJOCO, zoo_hyperparameters
from ..settings.retired import retired_message

# When VecNormalize's observation statistics learn (qntrpo.integrations.sb3.RolloutMeanStd).
OBS_NORM_UPDATES = ("step", "rollout")

CHECKPOINT_FILES = ("checkpoints/latest.zip", "checkpoints/latest-vecnormalize.pkl")  # what --resume loads


def peer_class(algo: str) -> Any:
    """The Stable-Baselines3 algorithm class of a peer: sb3-contrib's TRPO, or the same with QNTRM's step."""
    _require_sb3()
    if algo == "sb3-qntrpo":
        from .sb3 import QNTRPO

        return QNTRPO
    from sb3_contrib import TRPO

    return TRPO


def peer_settings(algo: str) -> set[str]:
    """The settings a peer takes: the rl-zoo hyperparameters, when its observation statistics learn
    (``obs_norm_update``), and for sb3-qntrpo its policy step's."""
    step = set(QNTRPO_STEP_SETTINGS) if algo == "sb3-qntrpo" else set()
    return set(ZOO_TRPO_MUJOCO) | {"obs_norm_update"} | step


def default_obs_norm_update(algo: str) -> str:
    """When a peer's observation statistics learn unless told: per rollout for sb3-qntrpo (the class's
    default, the engine's timing), at every step for sb3-trpo (VecNormalize's, as rl-zoo runs it)."""
    return "rollout" if algo == "sb3-qntrpo" else "step"


def _require_sb3():
    try:
        import sb3_contrib  # noqa: F401
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise ConfigError("the sb3-trpo peer needs sb3-contrib: pip install 'qntrpo[sb3]'") from None


def _vec_env(env_id: str, n_envs: int, seed: int):
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env(env_id, n_envs=n_envs, seed=seed)


def policy_for(env_id: str) -> tuple[str, dict[str, Any], bool]:
    """The SB3 policy a peer trains on ``env_id``, its ``policy_kwargs`` and whether VecNormalize normalises
    the observations: ``MlpPolicy`` on a Box, normalised; on an image (a 3-D ``uint8`` or ``bool``
    Box), ``CnnPolicy`` with the engine's encoder (:func:`qntrpo.integrations.sb3.image_policy_kwargs`), the
    pixels scaled and not normalised, as the engine reads them. Any other space is refused in one line,
    before any work."""
    import gymnasium as gym

    from ..policy.envs import check_env_id
    from ..policy.spaces import is_image

    check_env_id(env_id)  # a namespaced id (MinAtar/Breakout-v1) registers its package's envs
    env = gym.make(env_id)
    space = env.observation_space
    env.close()
    if is_image(space):
        from .sb3 import image_policy_kwargs

        return "CnnPolicy", image_policy_kwargs(), False
    if isinstance(space, gym.spaces.Box):
        return "MlpPolicy", {}, True
    raise ConfigError(
        f"the sb3 peers train on a Box or an image observation, and {env_id} observes {space}: "
        "train qntrpo.integrations.sb3.QNTRPO with MultiInputPolicy yourself, or wrap the env "
        "(gymnasium.wrappers.FlattenObservation)"
    )


def _save_state(model, vecnorm, run: Any, stem: str) -> None:
    """The model and its statistics as the run's files ``STEM.zip`` and ``STEM-vecnormalize.pkl``, written
    through the run's held directory (:meth:`~qntrpo.run.RunDirectory.write_bytes`)."""
    import io as _io
    import pickle

    buffer = _io.BytesIO()
    model.save(buffer)
    run.write_bytes(f"{stem}.zip", buffer.getvalue())
    run.write_bytes(f"{stem}-vecnormalize.pkl", pickle.dumps(vecnorm))


def check_loadable(run_dir: str | Path, names: tuple[str, ...], doing: str) -> None:
    """Refuse, in one line, to load the files ``names`` of a peer run (pickles) if any came from elsewhere
    (:meth:`~qntrpo.run.RunDirectory.is_trusted`); ``doing`` says what was asked (``evaluate``)."""
    from ..run import RunDirectory

    run = RunDirectory(run_dir)
    if not all(run.is_trusted(run.path / name) for name in names):
        raise ConfigError(
            f"cannot {doing} {run.path}: it came from an archive, and its {names[0]} and VecNormalize statistics "
            "are pickles, which qntrpo does not load from elsewhere; a report reads its packed eval.json instead "
            f"when that holds as many episodes (the spec's eval_episodes), or rerun it here: remove {run.path} "
            "and sweep again"
        )
    missing = [name for name in names if not (run.path / name).is_file()]
    if missing and len(missing) < len(names):  # unpack writes no pickle: an unpacked run, copied without its marker
        raise ConfigError(
            f"cannot {doing} {run.path}: it holds no {', '.join(missing)}, which a peer run made here writes "
            "(a run unpacked from an archive carries none: its pickles stay behind); a report reads its packed "
            f"eval.json instead, or rerun it here: remove {run.path} and sweep again"
        )


def _load_model(algorithm: Any, path: Path, **kwargs: Any) -> Any:
    """``algorithm.load`` of a peer's zip that :func:`check_loadable` let through (made on this machine):
    :class:`qntrpo.integrations.sb3.QNTRPO` is told so (``trusted=True``), as sb3-contrib's TRPO loads any zip."""
    from .sb3 import QNTRPO

    return algorithm.load(path, trusted=True, **kwargs) if algorithm is QNTRPO else algorithm.load(path, **kwargs)


def evaluate_peer(run_dir: str | Path, episodes: int, seed: int = 1_000_003, env: str | None = None) -> list[float]:
    """Deterministic returns of a finished peer run, with its normalisation statistics frozen. A run
    unpacked from an archive is refused (:func:`check_loadable`): its files are never unpickled. The
    run's env id imports a module only if ``env`` names it (:func:`~qntrpo.policy.envs.check_env_id`)."""
    import pickle

    from ..policy.envs import check_env_id

    run_dir = Path(run_dir)
    check_loadable(run_dir, ("model.zip", "model-vecnormalize.pkl"), "evaluate")
    config = read_json(run_dir / "config.json", str(run_dir / "config.json"), 2**20)
    env_id, algorithm = config["env_id"], peer_class(config["algo"])
    check_env_id(env_id, read_from=None if env is not None and env == env_id else str(run_dir / "config.json"))
    vecnorm = pickle.loads((run_dir / "model-vecnormalize.pkl").read_bytes())
    model = _load_model(algorithm, run_dir / "model.zip", device="cpu")
    return deterministic_returns(model, vecnorm, env_id, episodes, seed)


def deterministic_returns(model, vecnorm, env_id: str, episodes: int, seed: int) -> list[float]:
    """Returns of ``episodes`` episodes of the model's deterministic action, observations normalised by
    ``vecnorm``'s statistics (not updated)."""
    import gymnasium as gym

    from ..policy.envs import register_namespace

    register_namespace(env_id)  # a namespaced id (MinAtar/Breakout-v1): its package registers it when asked
    env = gym.make(env_id)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(vecnorm.normalize_obs(obs[None]), deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action[0])
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return returns


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m qntrpo.integrations.peer", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--total-steps", type=int, required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--label", default=None, help="the run's name in reports (default: the algorithm)")
    parser.add_argument(
        "--algo",
        default="sb3-trpo",
        choices=list(PEERS),
        help="sb3-trpo (sb3-contrib's TRPO) or sb3-qntrpo (qntrpo.integrations.sb3.QNTRPO, its policy step QNTRM)",
    )
    parser.add_argument("--eval-every", type=int, default=10, help="iterations between deterministic evaluations")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--checkpoint-every", type=int, default=10)
    parser.add_argument("--resume", action="store_true")
    parser.add_argument(
        "--tensorboard", default=None, metavar="DIR", help="SB3's TensorBoard log, in DIR/<env>/<label>/seed-<s>"
    )
    for key in ZOO_TRPO_MUJOCO:
        parser.add_argument("--" + key.replace("_", "-"), type=type(ZOO_TRPO_MUJOCO[key]), default=None)
    parser.add_argument(
        "--obs-norm-update",
        default=None,
        choices=OBS_NORM_UPDATES,
        help="when VecNormalize's observation statistics learn: at every step (SB3's) or once per rollout, "
        "from all its observations, as the engine's do (RolloutMeanStd); default: the algorithm's own, step "
        "for sb3-trpo and rollout for sb3-qntrpo, and on --resume the run's",
    )
    step_settings = sorted(QNTRPO_STEP_SETTINGS)
    for key in step_settings:
        parser.add_argument("--" + key.replace("_", "-"), default=None, help="sb3-qntrpo's policy step")
    parser.add_argument(
        "--preset",
        default=None,
        choices=sorted(PRESETS),
        help="sb3-qntrpo's step from a preset (paper: the paper's); default: the class's, the library's defaults",
    )
    args = parser.parse_args(argv)
    step = {key: getattr(args, key) for key in step_settings if getattr(args, key) is not None}
    from ..run import RunDirectory

    run = RunDirectory(args.out)
    try:
        _require_sb3()
        if args.resume:  # before anything is built: a run from elsewhere is not unpickled
            check_loadable(args.out, CHECKPOINT_FILES, "resume")
        if (step or args.preset is not None) and args.algo != "sb3-qntrpo":
            named = [*map(flag, step), *(["--preset"] if args.preset is not None else [])]
            raise ConfigError(f"{', '.join(named)}: settings of --algo sb3-qntrpo, not of {args.algo}")
        if step:  # checked and converted as the class checks them, from its defaults or preset, before any work
            base = PRESETS[args.preset].resolve("qntrpo", args.env) if args.preset is not None else {}
            config = QNTRPOConfig.from_dict({**{k: v for k, v in base.items() if k in QNTRPO_STEP_SETTINGS}, **step})
            step = {key: getattr(config, key) for key in step}
        run.lock()  # one writer per run directory, as qntrpo train: held until this process ends
        obs_norm_update = _obs_norm_update(args, run)
    except ConfigError as exc:
        print(f"error: {exc.for_cli()}", file=sys.stderr)
        return 2
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from ..engine.agent import machine, versions
    from .sb3 import end_rollout, statistics_per_rollout

    torch.set_num_threads(1)
    try:
        policy, policy_kwargs, norm_obs = policy_for(args.env)
    except ConfigError as exc:
        print(f"error: {exc.for_cli()}", file=sys.stderr)
        return 2
    params = zoo_hyperparameters(args.env)
    params.update({k: v for k, v in vars(args).items() if k in ZOO_TRPO_MUJOCO and v is not None})
    params.update(step)
    checkpoints = run.checkpoint_dir
    rows: list[dict[str, Any]] = []
    n_envs = params.pop("n_envs")
    train_env = VecNormalize(_vec_env(args.env, n_envs, args.seed), norm_obs=norm_obs, gamma=params["gamma"])
    if obs_norm_update == "rollout":  # sb3-contrib's TRPO has no such setting: the peer gives it the statistics
        statistics_per_rollout(train_env)
    timing = {"obs_norm_update": obs_norm_update} if args.algo == "sb3-qntrpo" else {}  # the class's own setting
    latest = checkpoints / "latest.zip"
    if args.resume and latest.exists():
        import pickle

        vecnorm = pickle.loads((checkpoints / "latest-vecnormalize.pkl").read_bytes())
        vecnorm.set_venv(_vec_env(args.env, n_envs, args.seed + 7919))
        train_env = vecnorm
        if obs_norm_update == "rollout":  # saved as SB3's own statistics, from between two rollouts
            statistics_per_rollout(train_env)
        model = _load_model(peer_class(args.algo), latest, env=train_env, device="cpu", **timing)
        if getattr(model, "retired_settings", None):  # saved with a setting since retired: it cannot go on
            print(f"error: cannot resume {run.path}: {retired_message(model.retired_settings)}", file=sys.stderr)
            return 2
        progress = run.read_progress()
        rows = [r for r in progress.to_dict("records") if r["env_steps"] <= model.num_timesteps]
    else:
        run.path.mkdir(parents=True, exist_ok=True)
        # sb3-qntrpo's step: the class's (the library's defaults) or the preset's, with the spec's settings on top
        preset = {"preset": args.preset} if args.algo == "sb3-qntrpo" else {}
        model = peer_class(args.algo)(
            policy, train_env, seed=args.seed, device="cpu", policy_kwargs=policy_kwargs, **preset, **timing, **params
        )
        params.update(getattr(model, "qntrm_settings", {}))  # sb3-qntrpo records every step setting
        run.write_json(
            "config.json",
            {
                "algo": args.algo,
                "label": args.label or args.algo,
                "env_id": args.env,
                "seed": args.seed,
                "total_steps": args.total_steps,
                "preset": args.preset,
                "hyperparameters": {
                    "n_envs": n_envs,
                    **params,
                    "policy": policy,
                    "normalize": True,  # VecNormalize: the rewards scaled, and the observations unless images
                    "normalize_obs": norm_obs,
                    "obs_norm_update": obs_norm_update,
                },
                "versions": {**versions(), "sb3_contrib": sys.modules["sb3_contrib"].__version__},
                "machines": [machine()],
                "command": sys.argv,
            },
        )

    class ProgressWriter(BaseCallback):
        """One progress row per SB3 iteration (a rollout and the train() after it).

        SB3 has no hook after train(), so a row is completed at the start of the next rollout (or at the end
        of training): its wall time runs from one rollout start to the next.
        """

        def _on_training_start(self) -> None:
            self.pending: dict[str, Any] | None = None

        def _on_rollout_start(self) -> None:
            self._flush()
            self.started = time.perf_counter()
            self.episodes: list[float] = []

        def _on_step(self) -> bool:
            self.episodes += [info["episode"]["r"] for info in self.locals.get("infos", []) if "episode" in info]
            return True

        def _on_rollout_end(self) -> None:
            end_rollout(train_env)  # a rollout normalised by the statistics before it, for sb3-trpo too
            self.observations = self.locals["rollout_buffer"].observations  # reset() makes a new array: this one stays
            self.pending = {
                "iteration": len(rows) + 1,
                "env_steps": self.num_timesteps,
                "episodes": len(self.episodes),
                "return_mean": float(np.mean(self.episodes)) if self.episodes else float("nan"),
                "time_sampling": time.perf_counter() - self.started,
            }

        def _on_training_end(self) -> None:
            self._flush()

        def _flush(self) -> None:
            if self.pending is None:
                return
            row, self.pending = self.pending, None
            row["time_total"] = time.perf_counter() - self.started
            row.update(step_columns(self.model, self.observations))
            if row["iteration"] % args.eval_every == 0:
                row["eval_return"] = float(
                    np.mean(
                        deterministic_returns(self.model, train_env, args.env, args.eval_episodes, args.seed + 10_000)
                    )
                )
            rows.append(row)
            run.write_text("progress.csv", _csv(rows))
            if row["iteration"] % args.checkpoint_every == 0:
                _save_state(self.model, train_env, run, "checkpoints/latest")

    run.make_directory("checkpoints")
    if args.tensorboard is not None:  # SB3's own logger and tags, in the layout of qntrpo train --tensorboard
        from stable_baselines3.common.logger import configure

        from .tensorboard import run_log_dir

        label = run.read_config()["label"]
        model.set_logger(configure(str(run_log_dir(args.tensorboard, args.env, label, args.seed)), ["tensorboard"]))
    remaining = args.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=ProgressWriter(), reset_num_timesteps=not args.resume)
    _save_state(model, train_env, run, "model")
    return 0


def _obs_norm_update(args: argparse.Namespace, run: Any) -> str:
    """When the run's observation statistics learn: ``--obs-norm-update``, else on ``--resume`` the run's own
    (``step`` for one written before the peer recorded it), else the algorithm's default (``rollout`` for
    sb3-qntrpo, the class's; ``step`` for sb3-trpo, VecNormalize's). A resume with the other timing is refused;
    a run with no checkpoint yet starts afresh, as a new one."""
    started = args.resume and (run.path / CHECKPOINT_FILES[0]).exists()
    saved = run.read_config()["hyperparameters"].get("obs_norm_update", "step") if started else None
    if saved is not None and args.obs_norm_update not in (None, saved):
        raise ConfigError(
            f"cannot resume {run.path} with obs_norm_update={args.obs_norm_update}: it was started with {saved}; "
            f"resume it with obs_norm_update={saved}",
            ("obs_norm_update",),
        )
    return args.obs_norm_update or saved or default_obs_norm_update(args.algo)


# What train() logged, as the engine's progress.csv names it: sb3-contrib's TRPO and qntrpo.integrations.sb3.QNTRPO log
# these two, and QNTRPO its inner loop's QNTRMDetails under their own names (INNER_STEP_COLUMNS).
LOGGED_AS = {"train/kl_divergence_loss": "kl", "train/is_line_search_success": "step_accepted"}
INNER_STEP_COLUMNS = tuple(f.name for f in dataclasses.fields(QNTRMDetails) if f.name != "solver_status")


def step_columns(model: Any, observations: np.ndarray) -> dict[str, float]:
    """The last policy step's diagnostics in the engine's ``progress.csv`` columns, so that a report sets a
    peer's KL per iteration, entropy and inner-step kinds beside the engine's: what ``train()`` logged (SB3
    keeps it until the next rollout's dump), and the mean entropy of the stepped policy on the rollout's
    ``observations`` (the engine's ``entropy``)."""
    import torch
    from stable_baselines3.common.utils import obs_as_tensor

    logged = model.logger.name_to_value
    columns = {name: float(logged[key]) for key, name in LOGGED_AS.items() if key in logged}
    columns.update({name: float(logged[f"train/{name}"]) for name in INNER_STEP_COLUMNS if f"train/{name}" in logged})
    if columns:  # train() ran after this rollout
        flat = observations.reshape(-1, *observations.shape[2:])  # (n_steps, n_envs, ...) → one batch
        with torch.no_grad():
            entropy = model.policy.get_distribution(obs_as_tensor(flat, model.device)).entropy()
        columns["entropy"] = float(entropy.mean())
    return columns


def _csv(rows: list[dict[str, Any]]) -> str:
    import pandas as pd

    return pd.DataFrame(rows).to_csv(index=False)


if __name__ == "__main__":
    sys.exit(main())
