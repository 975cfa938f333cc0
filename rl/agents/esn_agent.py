"""ESN_lr with Stable-Baselines3's interface: ``learn``, ``predict``, ``save``/``load``,
over the library's own critic (:class:`~rl.critics.ESNCritic`) and trainer
(:class:`~rl.trainers.FiniteHorizonTrainer`)."""

from __future__ import annotations

import numbers
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from torch_esn import checks

from ..critics import ESNCritic
from ..schedules import PiecewiseConstant
from ..trainers import Exploration, FiniteHorizonTrainer
from .environments import as_batched

# ε over the first learn's steps: 0.3, then 0.1 from 20 %, 0.03 from 50 %, greedy from 90 %
# (the CartPole harness's schedule, as fractions)
EPSILON_VALUES = (0.3, 0.1, 0.03, 0.0)
EPSILON_SWITCHES = (0.2, 0.5, 0.9)
_FORMAT = "torch_esn.ESNAgent"


class ESNAgent:
    r"""ESN_lr (thesis ch. 5–6) as an agent with Stable-Baselines3's interface.

    Q(s, a) = wᵀz + c is read from the features z of the echo state action a would lead
    to (:class:`~rl.critics.ESNCritic`: an N-unit reservoir driven by the observation and
    the action); every ``fit_every`` steps the readout is refitted in closed form to the
    finite-horizon returns :math:`\sum_{k<h} \gamma^k r_{t+k}` of the last ``window`` steps
    (:class:`~rl.trainers.FiniteHorizonTrainer`), and actions are ε-greedy. This class only
    builds and drives those two: ``learn`` is the trainer's ``run``.

    The environment: a Gymnasium ``Env`` or a one-element ``VectorEnv`` (``Discrete``
    actions, a one-dimensional ``Box`` observation; the env's own rewards; an episode's
    truncation ends it as a termination does), or one of this library's batched
    environments with one element (``Acrobot(1, observe="angles")``: its rewards and goal
    shaping). Recurrent like sb3-contrib's RecurrentPPO: :meth:`predict` takes and returns
    the echo state.

    Args:
        env: the environment (above); None only through :meth:`load`.
        hidden_size: N. horizon: h. gamma: γ. window: rows the readout is fitted on (a
            sliding window). fit_every: steps between refits. ridge: the ridge, on
            standardised features.
        epsilon: ε: a number, a function of the step, or None for :data:`EPSILON_VALUES`
            switched at :data:`EPSILON_SWITCHES` of the first ``learn``'s steps.
        hold: random actions are held for U{1, …, hold} steps.
        episode_start: ``"rest"`` (the echo state starts at the reservoir's rest state
            under the first observation) or ``"zero"``.
        observe: indices of the observation entries fed (all when None).
        action_values: the torque or force of each action, fed as one value (else the
            actions are unordered and fed one-hot).
        shaping: ``{env attribute: schedule}`` of goal shaping (the library's envs).
        seed: the reservoir's draw, the exploration streams and the environment's first
            reset.
        tensorboard_log: a folder for TensorBoard (sb3's tags: ``rollout/ep_len_mean``,
            ``rollout/ep_rew_mean``, ``time/fps``, …); verbose: print a line per refit
            window (1) or nothing (0).
        device: of the critic (the library's envs on that device too).
        critic_kwargs, trainer_kwargs: further settings of the critic and the trainer
            (the reservoir's ``spectral_radius``, ``input_scale``, …; ``select_readouts``).
        spaces: without an env, what :meth:`load` saved of the env the agent was made for
            (its observation size, actions, action start and observation normalisation).
    """

    def __init__(
        self,
        env,
        *,
        hidden_size: int = 200,
        horizon: int = 100,
        gamma: float = 1.0,
        window: int = 20_000,
        fit_every: int = 1000,
        ridge: float = 1e-6,
        epsilon: float | Callable[[int], float] | None = None,
        hold: int = 1,
        episode_start: str = "rest",
        observe=None,
        action_values=None,
        shaping: dict | None = None,
        seed: int = 0,
        tensorboard_log: str | os.PathLike | None = None,
        verbose: int = 0,
        device: str = "cpu",
        critic_kwargs: dict | None = None,
        trainer_kwargs: dict | None = None,
        spaces: dict | None = None,
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise ValueError(f"seed must be an int, got {seed!r}")
        if epsilon is not None and not callable(epsilon):
            epsilon = checks.finite_number("epsilon", epsilon, minimum=0.0, maximum=1.0)
        self.seed, self.epsilon = int(seed), epsilon
        self.hold = checks.positive_int("hold", hold)
        self.shaping = dict(shaping or {})
        self.tensorboard_log, self.verbose = tensorboard_log, verbose
        named = dict(horizon=horizon, gamma=gamma, window=window, fit_every=fit_every, ridge=ridge)
        _refuse_overlap("trainer_kwargs", trainer_kwargs, named)
        self.trainer_settings = {
            "standardize": True,
            "fit_random": True,
            **(trainer_kwargs or {}),
            **named,
        }
        self.env = None
        self.observe = None if observe is None else [int(i) for i in observe]
        self.action_values = None if action_values is None else tuple(action_values)
        if env is not None:
            self.env, spaces = as_batched(
                env,
                observe=self.observe,
                action_values=action_values,
                seed=self.seed,
                device=device,
            )
        elif spaces is None:
            raise ValueError("give an env (or, to predict only, the spaces load saves)")
        self.spaces = dict(spaces)
        self.action_start = int(spaces["action_start"])
        self.center = None if spaces["center"] is None else np.asarray(spaces["center"])
        self.scale = None if spaces["scale"] is None else np.asarray(spaces["scale"])
        observation_size, actions = int(spaces["observation_size"]), spaces["actions"]
        # Gymnasium observations arrive normalised to [−1, 1]: a unit input scale for them,
        # the thesis's reservoir (ESNCritic's defaults) for the library's environments
        normalised = {"input_scale": 1.0} if self.center is not None else {}
        _refuse_overlap(
            "critic_kwargs",
            critic_kwargs,
            ("hidden_size", "observation_size", "actions", "episode_start", "seed", "device"),
        )
        self.critic_settings = {
            **normalised,
            **(critic_kwargs or {}),
            "hidden_size": hidden_size,
            "observation_size": observation_size,
            "actions": actions,
            "episode_start": episode_start,
        }
        self.device = device
        self.critic = ESNCritic(1, seed=self.seed, device=device, **self.critic_settings)
        self.trainer: FiniteHorizonTrainer | None = None
        self.schedule_steps: int | None = None  # the first learn's steps (ε's default)
        self.num_timesteps = 0
        self._predict_rng = np.random.default_rng(self.seed)

    # ------------------------------------------------------------------ learning
    def _epsilon_schedule(self, steps: int) -> Callable[[int], float]:
        if callable(self.epsilon):
            return self.epsilon
        if self.epsilon is not None:
            return PiecewiseConstant((self.epsilon,), ())
        return PiecewiseConstant.switched_at(
            EPSILON_VALUES, [round(f * steps) for f in EPSILON_SWITCHES]
        )

    def _setup(self, steps: int, tb_log_name: str) -> FiniteHorizonTrainer:
        if self.trainer is not None:
            return self.trainer
        if self.env is None:
            raise RuntimeError("this agent was loaded without an env: load(path, env=...) to learn")
        self.schedule_steps = steps
        writer = None
        if self.tensorboard_log is not None:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(_next_run(Path(self.tensorboard_log), tb_log_name))
        self.trainer = FiniteHorizonTrainer(
            self.env,
            self.critic,
            Exploration(self._epsilon_schedule(steps), hold=self.hold),
            seed=self.seed,
            writer=writer,
            **self.trainer_settings,
        )
        return self.trainer

    def learn(
        self,
        total_timesteps: int,
        callback: Callable[[ESNAgent], bool | None] | None = None,
        tb_log_name: str = "ESNAgent",
        progress_bar: bool = False,
    ) -> ESNAgent:
        """Train for ``total_timesteps`` more environment steps (a later call continues:
        schedules, windows and episodes go on). ``callback(agent)`` is called every
        ``fit_every`` steps; returning False stops. ``progress_bar`` needs ``tqdm``."""
        steps = checks.positive_int("total_timesteps", total_timesteps)
        trainer = self._setup(steps, tb_log_name)
        bar = _progress_bar(steps) if progress_bar else None
        target = trainer.step_count + steps
        every = trainer.fit_every
        try:
            while trainer.step_count < target:
                before = trainer.step_count
                trainer.run(min(target, (before // every + 1) * every), shaping=self.shaping)
                self.num_timesteps = trainer.step_count
                if bar is not None:
                    bar.update(trainer.step_count - before)
                if self.verbose:
                    print(f"{self.num_timesteps} steps: {self._summary()}")
                if callback is not None and callback(self) is False:
                    break
        finally:
            if bar is not None:
                bar.close()
        return self

    def _summary(self) -> str:
        records = self.trainer.recorder.records
        if not len(records):
            return "no goal record yet"
        return f"{int(records[-1].sum())} terminations in the last {self.trainer.log_every} steps"

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The actions for ``observation`` (M,) or (n, M), and the echo states they lead to.

        ``state`` (n, N) is what the last call returned (None: every row starts an
        episode); ``episode_start`` (n,) marks rows whose episode starts with this
        observation. ``deterministic=False`` takes ε-greedy actions at the training's
        current ε. Unlike Stable-Baselines3, ``deterministic`` defaults to True: ESN_lr's
        policy is the greedy one; its ε-greedy actions are for exploring. Returns
        ``(action, state)``: the env's actions, () or (n,), and the echo states (n, N), as
        Stable-Baselines3's recurrent policies do."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = obs.reshape(1, -1) if single else obs
        if obs.ndim != 2:
            raise ValueError(f"observation must be (M,) or (n, M), got shape {obs.shape}")
        if self.center is not None:
            if obs.shape[1] != len(self.center):
                raise ValueError(
                    f"observation must have {len(self.center)} entries, got shape {obs.shape}"
                )
            obs = (obs - self.center) / self.scale
        if self.observe is not None:
            obs = obs[:, self.observe]
        critic = self.critic
        M, N = critic.observation_size, critic.h.shape[1]
        if obs.shape[1] != M:
            raise ValueError(f"observation must have {M} entries, got shape {obs.shape}")
        obs_t = torch.as_tensor(obs, dtype=critic.h.dtype, device=critic.h.device)
        n = len(obs_t)
        starts = critic.start_states(obs_t)
        if state is None:
            h = starts
        else:
            h = torch.as_tensor(np.asarray(state), dtype=critic.h.dtype, device=critic.h.device)
            if h.shape != (n, N):
                raise ValueError(f"state must have shape ({n}, {N}), got {tuple(h.shape)}")
            if episode_start is not None:
                start = np.asarray(episode_start, dtype=bool).reshape(-1)
                if start.shape != (n,):
                    raise ValueError(f"episode_start must have {n} entries, got {start.shape}")
                mask = torch.as_tensor(start, device=h.device).unsqueeze(-1)
                h = torch.where(mask, starts, h)
        z = critic.features_of(obs_t, h)  # (n, C, F)
        q = critic.readout(z)[..., 0]
        action = q.argmax(-1).cpu().numpy()
        if not deterministic:
            eps = self._current_epsilon()
            explore = self._predict_rng.random(n) < eps
            action = np.where(
                explore, self._predict_rng.integers(critic.num_actions, size=n), action
            )
        rows = torch.arange(n, device=z.device)
        chosen = z[rows, torch.as_tensor(action, device=z.device)]
        new_state = chosen[:, critic.state_columns].cpu().numpy()
        action = action.astype(np.int64) + self.action_start
        return (action[0] if single else action), new_state

    def _current_epsilon(self) -> float:
        if self.trainer is not None:
            return float(self.trainer.exploration.epsilon(self.num_timesteps))
        if self.schedule_steps is None and self.epsilon is None:
            return EPSILON_VALUES[0]  # the default schedule's start, before any learn
        return float(self._epsilon_schedule(self.schedule_steps or 1)(self.num_timesteps))

    # ------------------------------------------------------------------ saving
    def _settings(self) -> dict:
        """The arguments that rebuild this agent (a schedule given as a function is not
        saved: ε then falls back to a number given, or the default)."""
        critic = dict(self.critic_settings)
        trainer = dict(self.trainer_settings)
        named = {k: trainer.pop(k) for k in ("horizon", "gamma", "window", "fit_every", "ridge")}
        return dict(
            **named,
            hidden_size=critic.pop("hidden_size"),
            episode_start=critic.pop("episode_start"),
            epsilon=None if callable(self.epsilon) else self.epsilon,
            hold=self.hold,
            observe=self.observe,
            action_values=self.action_values,
            seed=self.seed,
            device=str(self.device),
            critic_kwargs={
                k: v for k, v in critic.items() if k not in ("observation_size", "actions")
            },
            trainer_kwargs=trainer,
            spaces=dict(self.spaces),
        )

    def save(self, path: str | os.PathLike) -> None:
        """Write the agent (its settings and its critic: reservoir, readout) to ``path``,
        for :meth:`load` (``torch.load(weights_only=True)``-safe). Schedules given as
        functions (ε, shaping) are not saved: give them to :meth:`load`."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        saved = {
            "format": _FORMAT,
            "settings": self._settings(),
            "critic": self.critic.state_dict(),
            "schedule_steps": self.schedule_steps,
            "num_timesteps": self.num_timesteps,
        }
        torch.save(saved, path)

    @classmethod
    def load(cls, path: str | os.PathLike, env=None, **kwargs) -> ESNAgent:
        """The agent :meth:`save` wrote, for ``env`` (None: to predict only); ``kwargs``
        override saved settings (``epsilon``, ``shaping``, ``tensorboard_log``, …)."""
        try:
            saved = torch.load(path, weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as error:
            raise ValueError(f"{os.fspath(path)} is not an ESNAgent file ({error})") from error
        if not isinstance(saved, dict) or saved.get("format") != _FORMAT:
            raise ValueError(f"{os.fspath(path)} is not an ESNAgent file")
        settings = {**saved["settings"], **kwargs}
        agent = cls(env, **settings)
        agent.critic.load_state_dict(saved["critic"])
        agent.schedule_steps = saved["schedule_steps"]
        agent.num_timesteps = saved["num_timesteps"]
        return agent

    def save_checkpoint(self, path: str | os.PathLike) -> None:
        """Everything a resumed ``learn`` needs (critic, trainer, environment, streams):
        ``load_checkpoint`` then continues exactly as an uninterrupted run. Needs an
        environment that can be saved (the library's batched ones)."""
        if self.trainer is None:
            raise RuntimeError("learn before saving a checkpoint (there is no trainer yet)")
        state = {
            "format": _FORMAT + ".checkpoint",
            "schedule_steps": self.schedule_steps,
            "trainer": self.trainer.state_dict(),
        }
        torch.save(state, path)

    def load_checkpoint(self, path: str | os.PathLike) -> None:
        """Restore :meth:`save_checkpoint`'s state into this agent, built with the same
        settings and environment."""
        state = torch.load(path, weights_only=True)
        if not isinstance(state, dict) or state.get("format") != _FORMAT + ".checkpoint":
            raise ValueError(f"{os.fspath(path)} is not an ESNAgent checkpoint")
        self.trainer = None
        self._setup(state["schedule_steps"], "ESNAgent")
        self.trainer.load_state_dict(state["trainer"])
        self.num_timesteps = self.trainer.step_count


def _refuse_overlap(name: str, given: dict | None, own) -> None:
    both = sorted(set(given or {}) & set(own))
    if both:
        raise ValueError(f"{name} must not set {both}: they are ESNAgent's own arguments")


def _next_run(folder: Path, name: str) -> str:
    """``folder/name_k`` with k one more than the largest there, as Stable-Baselines3 names
    its runs."""
    taken = [p.name[len(name) + 1 :] for p in folder.glob(f"{name}_*")] if folder.exists() else []
    k = max([int(t) for t in taken if t.isdigit()], default=0) + 1
    return str(folder / f"{name}_{k}")


def _progress_bar(total: int):
    try:
        from tqdm.auto import tqdm
    except ImportError as error:
        raise ImportError("progress_bar=True needs tqdm: pip install tqdm") from error
    return tqdm(total=total, unit="step")
