"""The Lyapunov spectrum by Benettin's method with checkpoints (thesis 4.2, 5.5.1): ``benettin``."""
