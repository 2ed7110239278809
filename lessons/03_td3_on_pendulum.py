"""Lesson 3 — TD3 learns to swing up a pendulum, in under a minute.

    python lessons/03_td3_on_pendulum.py

Pendulum-v1 pays −(θ² + 0.1 θ̇² + 0.001 u²) per step for 200 steps: a random policy scores about
−1,200 to −1,500; a good swing-up about −150. We train TD3 (tinyrl/agents/td3.py) for 6,000 steps with
small 64-64 networks and evaluate the greedy policy before and after on the same seeded episodes.
"""

import numpy as np

from tinyrl.agents import TD3, TD3Config
from tinyrl.envs import EnvRunner, make_env
from tinyrl.evaluate import evaluate
from tinyrl.train import agent_policy

env, eval_env = make_env("Pendulum-v1"), make_env("Pendulum-v1")
cfg = TD3Config(hidden=(64, 64), actor_lr=1e-3, critic_lr=1e-3, gamma=0.98, batch_size=128, start_steps=500)
agent = TD3(env.observation_space.shape[0], env.action_space.shape[0], cfg, seed=1)
runner = EnvRunner(env, seed=1)

before = evaluate(agent_policy(agent, env), eval_env, episodes=5, seed=100).returns.mean()
print(f"untrained greedy policy: {before:8.1f}")
for step in range(1, 6001):
    metrics = agent.train_step(runner)           # lines [5]-[15] of the pseudocode, once
    if step % 1000 == 0:
        last = np.mean([ret for ret, *_ in runner.finished[-5:]]) if runner.finished else float("nan")
        print(f"step {step:5d}  recent training return {last:8.1f}  Q {metrics.get('q', 0):8.2f}")
after = evaluate(agent_policy(agent, env), eval_env, episodes=5, seed=100).returns.mean()
print(f"trained greedy policy:   {after:8.1f}")
assert after > before + 300, "TD3 should clearly beat its untrained self; try another seed if not"
print("Watch Q: it falls towards the (negative) discounted return the policy earns, then stops.")
