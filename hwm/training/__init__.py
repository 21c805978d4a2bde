"""Training loop shared by the models: accelerate, AdamW + warm-up/cosine, EMA, checkpoints, resume."""
