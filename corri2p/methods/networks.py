"""The training config of a method's network.

``network_train_conf(method, profile, data_dir, overrides, role)`` is, in order: the trainer's
defaults (:class:`corri2p.train.conf.TrainConf`, the paper profile) with the family's model and
loss configs, the profile preset (``corri2p/configs/train/<profile>.yaml``: ``cpu`` trains at
most 25 batches of 8 per epoch, 250 steps, on one torch thread), the family's layer for the
profile (e.g. its smaller network at ``cpu``), the method's ``network.train`` and
``network.profiles.<profile>`` layers, the data folder with its image size, and last the
``key=value`` overrides (a bench's ``net.<name>.<key>=value``). Under a protocol the family's
layers of it (all profiles, the profile, then the data folder's kind at the profile,
``ProtocolLayer.datasets``) come before the method's, and the method's
``by_protocol.<p>.network`` layers after them. ``network_train_layers`` gives that list as
named layers (``--explain KEY``); ``network_train_conf`` merges the same list.
"""

from .config import data_image_hw, network_train_conf, network_train_layers

__all__ = ["network_train_conf", "network_train_layers", "data_image_hw"]
