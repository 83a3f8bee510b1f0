"""The torch ELD: the paper's architecture as `eld_paper`, and our reading of its LSTNet."""

import torch

from model_export.model import CONFIGS, ELDConfig, GaussianBank, LSTNet, build


def test_eld_paper_has_the_papers_layers():
    model = build(CONFIGS["eld_paper"]).eval()
    cfg = model.cfg
    linears = [m for m in model.encoder if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(66, 128), (128, 256), (256, 512)]
    conv = model.temporal.conv
    assert (conv.in_channels, conv.out_channels, conv.kernel_size) == (512, 48, (2,))
    assert model.temporal.gru.hidden_size == 512 and model.temporal.skip_gru.hidden_size == 512
    assert not model.temporal.gru.bidirectional and cfg.skip == 5 and cfg.dropout == 0.5
    decoder = [m for m in model.decoder if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in decoder] == [(1024, 256), (256, 128), (128, 66)]
    out = model(torch.zeros(3, 120, 66))
    assert out.shape == (3, 120, 66) and out.abs().max() <= 1.0


def test_eld_paper_is_causal_and_eld_sees_both_ways():
    torch.manual_seed(0)
    x = torch.randn(1, 120, 66) * 0.3
    bumped = x.clone()
    bumped[0, 60] += 1.0
    for name, causal in (("eld_paper", True), ("eld", False)):
        cfg = CONFIGS[name]
        model = build(cfg).eval()
        pad = torch.zeros(1, 120, cfg.n_inputs - 66)
        a = model(torch.cat([x, pad], -1))
        b = model(torch.cat([bumped, pad], -1))
        before = (a[0, :60] - b[0, :60]).abs().max()
        after = (a[0, 60:] - b[0, 60:]).abs().max()
        assert after > 1e-4
        assert (before == 0) if causal else (before > 1e-4), name


class _EchoGRU(torch.nn.Module):
    """Stands in for the skip-GRU: returns its input sequence, so the re-interleaving can be checked."""

    def __init__(self):
        super().__init__()
        self.seen = None

    def forward(self, x):
        self.seen = x
        return x, None


def test_skip_layer_runs_over_the_p_interleaved_phases_and_puts_them_back_in_order():
    cfg = ELDConfig(window=20, skip=5, conv_filters=4, skip_hidden=4, rnn_hidden=8, dropout=0.0)
    net = LSTNet(cfg, n_features=4).eval()
    echo = _EchoGRU()
    net.skip_gru = echo
    h = torch.randn(2, 20, 4)
    out = net(h)
    conv = torch.relu(net.conv(torch.nn.functional.pad(h.transpose(1, 2), (1, 0)))).transpose(1, 2)
    assert echo.seen.shape == (2 * 5, 4, 4)  # batch x phases sequences of window/p steps
    torch.testing.assert_close(echo.seen[1], conv[0, 1::5])  # phase 1 of sample 0: frames 1, 6, 11, 16
    torch.testing.assert_close(out[..., 8:], conv)  # skip features back at their own frames


def test_smoothing_bank_matrix_is_the_replicate_padded_gaussian_convolution():
    """The bank's matrix product gives what smoothing each channel with each Gaussian over the
    replicate-padded window gives, for the window it was built for and for any other length."""
    scales = CONFIGS["eld"].smoothing_scales
    bank = GaussianBank(scales, channels=6, frames=120)
    torch.manual_seed(1)
    for frames in (120, 50):
        pose = torch.randn(3, frames, 6)
        padded = torch.nn.functional.pad(pose.transpose(1, 2), (bank.radius, bank.radius), mode="replicate")
        for s, sigma in enumerate(scales):
            taps = torch.arange(-bank.radius, bank.radius + 1, dtype=torch.float32)
            kernel = torch.exp(-0.5 * (taps / sigma) ** 2)
            kernel = (kernel / kernel.sum()).expand(6, 1, -1)
            expected = torch.nn.functional.conv1d(padded, kernel, groups=6).transpose(1, 2)
            assert torch.allclose(bank(pose)[:, :, s], expected, atol=1e-6), (frames, sigma)
    # a constant track stays constant at every scale (the weights of each output sum to one)
    flat = torch.full((1, 120, 6), 2.5)
    assert torch.allclose(bank(flat), torch.full((1, 120, len(scales), 6), 2.5), atol=1e-5)
