"""HOOF (Paul, Kurin and Whiteson, NeurIPS 2019) on Stable-Baselines3: baselines for the HMP comparison."""

from sb3_hmp.hoof.gamma_lambda_policy import GammaLambdaActorCriticPolicy
from sb3_hmp.hoof.hoof_a2c import HOOF_A2C
from sb3_hmp.hoof.hoof_trpo import HOOF_TRPO

# For rl-zoo registration (rl_zoo3.ALGOS.update(HOOF_ALGOS)).
HOOF_ALGOS = {"hoof_a2c": HOOF_A2C, "hoof_trpo": HOOF_TRPO}

__all__ = ["HOOF_A2C", "HOOF_ALGOS", "HOOF_TRPO", "GammaLambdaActorCriticPolicy"]
