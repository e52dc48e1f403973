"""AsyncShield adapter training: PPO-Lagrangian in JAX over the Rust simulator, ONNX export, A2C2 head.

Modules: `config` (the TOML config), `networks`, `normalizer`, `ppo_lag` (the algorithm), `train` (loop and
CLI), `export` (ONNX), `envs` (the Rust VecEnv and the Gymnasium env), `a2c2` (supervised residual head),
`logs`, `checkpoint`.
"""
