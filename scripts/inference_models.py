"""Models for the preference-inference study (docs/results/inference-*): standard-PPO experts
on both presets (one vmapped program each) and a 3-objective GPB PPO. Usage: python
scripts/inference_models.py (about 45 minutes on 2 CPU cores); writes runs/infer/."""

from gpbppo.ppo.config import PPOConfig
from gpbppo.training import train, train_many


def name(p):
    return "ppo-" + "-".join(f"{v:g}" for v in p)


P2 = [(1.0, 0.0), (0.7, 0.3), (0.5, 0.5), (0.2, 0.8), (0.0, 1.0)]
P3 = [(1.0, 0.0, 0.0), (0.1, 0.2, 0.7), (0.66, 0.32, 0.02), (0.33, 0.33, 0.34)]
root = "runs/infer"
train_many(
    PPOConfig(env_id="gather-2obj", total_steps=400_000, learning_rate=1e-3, preference=P2[0]),
    P2,
    0,
    [f"{root}/2obj/{name(p)}" for p in P2],
    progress=False,
)
print("2obj experts done", flush=True)
train(
    PPOConfig(env_id="gather-3obj", total_steps=2_000_000, learning_rate=1e-3),
    seed=0,
    out=f"{root}/3obj/gpb",
    progress=False,
    resume=False,
)
print("3obj gpb done", flush=True)
train_many(
    PPOConfig(env_id="gather-3obj", total_steps=400_000, learning_rate=1e-3, preference=P3[0]),
    P3,
    0,
    [f"{root}/3obj/{name(p)}" for p in P3],
    progress=False,
)
print("3obj experts done", flush=True)
