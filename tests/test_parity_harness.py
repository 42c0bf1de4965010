"""The parts of the official parity test that need no official checkout (tests/official_parity.py):
the CPU stand-in of SO-Net's ``index_max`` op, the weight mapping's refusals, the import
context, the skip reasons."""

from __future__ import annotations

import sys

import pytest
import torch
from official_parity import (
    ENV,
    MappingError,
    index_max_cpu,
    map_weights,
    official_modules,
    skip_reason,
)
from torch import nn


def test_index_max_is_the_first_arg_max_of_each_cluster():
    g = torch.Generator().manual_seed(0)
    B, C, N, M = 2, 3, 40, 6
    feats = torch.randint(0, 5, (B, C, N), generator=g).float()  # many ties
    seg = torch.randint(0, M - 1, (B, N), generator=g).int()  # cluster M - 1 stays empty
    out = index_max_cpu(feats, seg, M)
    assert out.shape == (B, C, M) and out.dtype == torch.int32
    for b in range(B):
        for c in range(C):
            for m in range(M):
                members = [n for n in range(N) if seg[b, n] == m]
                if not members:
                    assert out[b, c, m] == 0
                    continue
                best = max(feats[b, c, n] for n in members)
                assert out[b, c, m] == min(n for n in members if feats[b, c, n] == best)
    assert torch.equal(index_max_cpu(feats.double(), seg, M), out)


class Ours(nn.Module):
    def __init__(self, extra: bool = False, width: int = 4):
        super().__init__()
        self.enc = nn.Sequential(nn.Conv1d(3, width, 1, bias=False), nn.BatchNorm1d(width))
        self.head = nn.Conv1d(width, 2, 1)
        if extra:
            self.more = nn.Linear(2, 2)


class Theirs(nn.Module):
    def __init__(self):
        super().__init__()
        self.encoder = nn.Sequential(nn.Conv1d(3, 4, 1), nn.BatchNorm1d(4))  # bias before BN
        self.out = nn.Conv1d(4, 2, 1)
        self.fc = nn.Linear(4, 4)  # unused, ignored


PREFIXES = [("enc", "encoder"), ("head", "out")]


def test_map_weights_copies_every_tensor_and_zeroes_biases_in_front_of_batchnorm():
    torch.manual_seed(0)
    ours, theirs = Ours(), Theirs()
    with torch.no_grad():
        ours.enc[1].running_mean.fill_(0.3)
    mapping = map_weights(ours, theirs, PREFIXES, ignore=("fc.",))
    assert mapping["enc.0.weight"] == "encoder.0.weight"
    assert mapping["enc.1.running_mean"] == "encoder.1.running_mean"
    assert torch.equal(theirs.encoder[0].weight, ours.enc[0].weight)
    assert torch.equal(theirs.encoder[1].running_mean, ours.enc[1].running_mean)
    assert torch.equal(theirs.out.bias, ours.head.bias)
    assert torch.count_nonzero(theirs.encoder[0].bias) == 0
    x = torch.randn(2, 3, 5)
    ours.eval(), theirs.eval()
    assert torch.allclose(ours.head(ours.enc(x)), theirs.out(theirs.encoder(x)))


def test_map_weights_refuses_what_is_not_one_to_one():
    with pytest.raises(MappingError, match="not mapped: ours \\['more.weight'"):
        map_weights(Ours(extra=True), Theirs(), PREFIXES, ignore=("fc.",))
    with pytest.raises(MappingError, match="fc.weight"):
        map_weights(Ours(), Theirs(), PREFIXES)  # the fc not declared unused
    with pytest.raises(MappingError, match="shapes differ"):
        map_weights(Ours(width=5), Theirs(), PREFIXES, ignore=("fc.",))


def test_official_modules_imports_from_the_checkout_and_cleans_up(tmp_path):
    (tmp_path / "options.py").write_text("import index_max\nVALUE = 41\n")
    path_before = list(sys.path)
    with official_modules(tmp_path) as il:
        mod = il.import_module("options")
        assert mod.VALUE == 41 and mod.index_max.forward_cuda_shared_mem is index_max_cpu
        import torchvision.models.utils as tv_utils  # real or the stand-in

        assert callable(tv_utils.load_state_dict_from_url)
    assert "options" not in sys.modules and "index_max" not in sys.modules
    assert sys.path == path_before


def test_skip_reasons_name_the_variable_and_the_repository(tmp_path, monkeypatch):
    monkeypatch.delenv(ENV["corri2p"], raising=False)
    assert ENV["corri2p"] in skip_reason("corri2p") and "rsy6318/CorrI2P" in skip_reason(
        "corri2p")
    monkeypatch.setenv(ENV["deepi2p"], str(tmp_path))
    assert "not a checkout of lijx10/DeepI2P" in skip_reason("deepi2p")
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "networks_united.py").write_text("")
    assert skip_reason("deepi2p") == ""
