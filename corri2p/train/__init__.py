"""Training: the trainer library (``train(conf) -> run folder``), configs and helpers."""

from .conf import PROFILES, TrainConf, build_train_conf, preset_path
from .trainer import METHODS, load_trained, read_log, register_method, run_folder, train

__all__ = ["train", "build_train_conf", "TrainConf", "PROFILES", "preset_path", "METHODS",
           "register_method", "run_folder", "load_trained", "read_log"]
