"""The method zoo: registered methods (a trained network by key plus an inference pipeline),
selectable by name and group; training configs of the networks; pass one (``predict``).

Importing the package registers every method, the DeepI2P model (``deepi2p``) and its trainer
method (loss and validation).

>>> from corri2p.methods import select, network_train_conf, predict  # doctest: +SKIP
>>> [s.name for s in select(["table1"])]  # doctest: +SKIP
['corri2p', 'grid_cls_epnp', 'deepi2p_3d', 'deepi2p_2d']
"""

from . import deepi2p_loss as _deepi2p_loss
from .networks import NETWORKS, canonical_network, network_names, network_train_conf
from .predict import load_network, predict
from .registry import (
    describe_methods,
    get_method,
    group_members,
    list_methods,
    register_method_spec,
    select,
)
from .spec import GROUPS, MethodSpec
from .zoo import register_zoo as _register_zoo

_deepi2p_loss.register()
_register_zoo()

__all__ = ["MethodSpec", "GROUPS", "register_method_spec", "get_method", "list_methods",
           "group_members", "select", "describe_methods", "predict", "load_network",
           "network_train_conf", "canonical_network", "network_names", "NETWORKS"]
