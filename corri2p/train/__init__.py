"""Training: the trainer library (``train(conf, family) -> run folder``), configs and helpers."""

from .conf import PROFILES, TrainConf, build_train_conf, preset_path
from .trainer import read_log, run_folder, train, train_identity

__all__ = ["train", "build_train_conf", "TrainConf", "PROFILES", "preset_path", "run_folder",
           "train_identity", "read_log"]
