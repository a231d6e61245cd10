"""TD3 training on the tasks with TorchRL: config, factories, training loop, logs and checkpoints."""
