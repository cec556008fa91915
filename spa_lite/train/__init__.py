"""Pre-training machinery shared by every method: config, AdamW + OneCycle, EMA, atomic
checkpoints with bit-identical resume, the loop (metrics.csv, NaN guard), DDP support."""
from spa_lite.train.config import TrainConfig
from spa_lite.train.loop import NonFiniteLossError, train

__all__ = ["TrainConfig", "train", "NonFiniteLossError"]
