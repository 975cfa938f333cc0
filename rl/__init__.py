"""rl: reinforcement learning on torch_esn — batched environments, critics, trainers."""
