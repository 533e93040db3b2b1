"""
Finite-value checks that stop training at the first NaN or inf and name where it entered.

Each check runs before the value can reach the replay buffer or an optimizer, so an error leaves the stored data and
the parameters as they were before the offending step.
"""

from collections.abc import Mapping, Sequence

import numpy as np
import torch as th

from sb3_hmp.common.mpo_duals import MPODuals

_VEC_CHECK_NAN_HINT = (
    "Wrap the env in stable_baselines3.common.vec_env.VecCheckNan(env, raise_exception=True) to find the step "
    "and action that produce it."
)


class NonFiniteValueError(FloatingPointError):
    """A NaN or inf reached HMP; the message names the quantity and where it came from."""


def _describe(values: np.ndarray) -> str:
    n_nan, n_inf = int(np.isnan(values).sum()), int(np.isinf(values).sum())
    return ", ".join(part for part in (f"{n_nan} NaN" if n_nan else "", f"{n_inf} inf" if n_inf else "") if part)


def _by_key(name: str, observations: np.ndarray | Mapping[str, np.ndarray]) -> list[tuple[str, np.ndarray]]:
    if isinstance(observations, Mapping):
        return [(f"{name}[{key!r}]", values) for key, values in observations.items()]
    return [(name, observations)]


def check_finite_transition(
    observations: np.ndarray | Mapping[str, np.ndarray],
    next_observations: np.ndarray | Mapping[str, np.ndarray],
    actions: np.ndarray,
    rewards: np.ndarray,
) -> None:
    """
    Check one vectorized env step before it is stored.

    :param observations: s_t of every env, shape [n_envs, *obs_shape] (from the previous step or the reset); for a
        Dict observation space, a dict of such arrays, checked key by key.
    :param next_observations: s_{t+1} returned by ``env.step``, shape [n_envs, *obs_shape] (or a dict).
    :param actions: The actions taken, shape [n_envs, D].
    :param rewards: Rewards returned by ``env.step``, shape [n_envs].
    :raises NonFiniteValueError: Naming the first non-finite quantity and the envs that produced it.
    """
    reset_source = "returned by env.reset() or the previous env.step()"
    quantities = (
        *[(name, values, reset_source, _VEC_CHECK_NAN_HINT) for name, values in _by_key("observation", observations)],
        # Before the env's outputs: a non-finite action makes them non-finite too, and is the cause to report.
        (
            "action",
            actions,
            "sampled by the policy",
            "The policy parameters are probably corrupted: reload the last checkpoint.",
        ),
        *[
            (name, values, "returned by env.step()", _VEC_CHECK_NAN_HINT)
            for name, values in _by_key("next observation", next_observations)
        ],
        ("reward", rewards, "returned by env.step()", _VEC_CHECK_NAN_HINT),
    )
    for name, values, source, fix in quantities:
        values = np.asarray(values, dtype=np.float64)
        finite = np.isfinite(values)
        if not finite.all():
            bad_envs = np.flatnonzero(~finite.reshape(len(values), -1).all(axis=1)).tolist()
            raise NonFiniteValueError(
                f"HMP: non-finite {name} ({_describe(values)}) {source} in env(s) {bad_envs}; the transition was not "
                f"stored. {fix}"
            )


def check_finite_tensor(
    name: str, value: th.Tensor, gradient_step: int, inputs: Mapping[str, th.Tensor] | None = None
) -> None:
    """
    Check a loss or gradient norm before an optimizer uses it.

    :param name: What ``value`` is, e.g. ``"critic loss"``.
    :param value: The tensor to check.
    :param gradient_step: Index of the gradient step, for the message.
    :param inputs: Tensors ``value`` was computed from; the message lists those that are not finite either.
    :raises NonFiniteValueError: If ``value`` holds a NaN or inf.
    """
    if bool(th.isfinite(value).all()):
        return
    culprits = [key for key, tensor in (inputs or {}).items() if not bool(th.isfinite(tensor).all())]
    origin = f"non-finite inputs: {', '.join(culprits)}" if culprits else "all its inputs are finite, so it overflowed"
    raise NonFiniteValueError(
        f"HMP: the {name} is {_describe(value.detach().cpu().numpy())} at gradient step {gradient_step} ({origin}); "
        "no optimizer step was taken with it. Lower learning_rate or max_grad_norm, scale down the rewards "
        "(e.g. VecNormalize), or reload the last checkpoint."
    )


def all_finite(*values: th.Tensor) -> th.Tensor:
    """
    :param values: Tensors of any shapes.
    :return: One boolean tensor, True when every element of every value is finite; no host sync, so a step reads one
        flag for all its guards.
    """
    return th.isfinite(th.cat([value.detach().reshape(-1) for value in values])).all()


def duals_are_valid(duals: MPODuals) -> th.Tensor:
    """:return: One boolean tensor, True when eta, the penalty temperature and every lambda_p are finite and positive."""
    every_value = th.cat(
        [duals.temperature().reshape(-1), duals.penalty_temperature().reshape(-1), duals.multipliers().reshape(-1)]
    ).detach()
    return (th.isfinite(every_value) & (every_value > 0)).all()


def check_duals(duals: MPODuals, constraint_names: Sequence[str], gradient_step: int) -> None:
    """
    Check that eta, the penalty temperature and every lambda_p are finite and positive.

    :param duals: The dual variables.
    :param constraint_names: Names of the KL constraints, in the order of ``duals.multipliers()``.
    :param gradient_step: Index of the gradient step, for the message.
    :raises NonFiniteValueError: Naming every dual that is non-finite or not positive.
    """
    with th.no_grad():
        if bool(duals_are_valid(duals)):
            return
        values = {"temperature": duals.temperature(), "penalty temperature": duals.penalty_temperature()}
        values.update(zip((f"lambda[{name}]" for name in constraint_names), duals.multipliers().unbind(), strict=True))
        bad = [
            f"{name}={float(value.reshape(-1)[0])}"
            for name, value in values.items()
            if not bool((th.isfinite(value) & (value > 0)).all())
        ]
    raise NonFiniteValueError(
        f"HMP: dual variable(s) {', '.join(bad)} at gradient step {gradient_step} are not finite and positive; "
        "(their log-parameterization keeps them >= softplus(-18) + 1e-8, so they were set or loaded from outside). "
        "Reload the last checkpoint or pass finite initial_temperature / initial_selector_multiplier."
    )
