"""Methods: a family module (network, loss, validation, pipelines) per kind of method and one
YAML config per method, discovered by name (:mod:`.config`); the training config of a method's
network (:mod:`.networks`); pass one (:mod:`.predict`). The configs as files and their listing
are :mod:`corri2p.catalog` (no torch).

>>> from corri2p.methods import load_methods, select  # doctest: +SKIP
>>> [m.name for m in select(["table1"], load_methods())]  # doctest: +SKIP
['corri2p', 'deepi2p_2d', 'deepi2p_3d', 'grid_cls_epnp']

Importing the package imports no family; :func:`load_family` does, by name.
"""

from .config import (
    GROUPS,
    Method,
    MethodConf,
    NetworkConf,
    describe_methods,
    load_family,
    load_method,
    load_methods,
    method_configs_dir,
    method_dirs,
    read_configs,
    select,
)
from .family import PROTOCOLS, Family, Pipeline, ProtocolLayer
from .networks import network_train_conf, network_train_layers
from .predict import PredictTask, load_network, predict, predict_group

__all__ = ["GROUPS", "PROTOCOLS", "Family", "Pipeline", "ProtocolLayer", "Method", "MethodConf",
           "NetworkConf",
           "load_family", "load_method", "load_methods", "method_configs_dir", "method_dirs",
           "select", "describe_methods", "read_configs", "network_train_conf",
           "network_train_layers", "predict", "predict_group", "PredictTask", "load_network"]
