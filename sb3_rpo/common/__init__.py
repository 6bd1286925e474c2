"""What the algorithms share: the differentiable rollout and its buffer, the policy, the observation statistics, the
env adapter, the guards, the readout, the captured critic phase and data parallelism."""
