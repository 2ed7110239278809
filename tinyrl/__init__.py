"""tinyrl: DDPG and TD3 for continuous control, written from scratch in NumPy.

Where each idea lives:
    tinyrl.nn          layers with hand-written backward passes, MLP, target-network updates
    tinyrl.losses      losses and their gradients
    tinyrl.optim       Adam and SGD
    tinyrl.gradcheck   finite-difference gradient checks
    tinyrl.noise       Gaussian and Ornstein–Uhlenbeck exploration noise, decay schedules
    tinyrl.buffers     the replay buffer
    tinyrl.agents      ddpg.py and td3.py, each mirroring its paper's pseudocode
    tinyrl.envs        making environments, action rescaling, the env runner
    tinyrl.train       the training loop, evaluation, logging, checkpoints, resume
    tinyrl.policy      load_policy: a trained policy as a plain function
"""

__version__ = "0.1.0"

from .policy import load_policy  # noqa: E402

__all__ = ["load_policy", "__version__"]
