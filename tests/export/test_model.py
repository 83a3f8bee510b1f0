"""The torch ELD: the paper's architecture as `eld_paper`, and our reading of its LSTNet."""

import pytest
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


def test_local_fit_tracks_follow_straight_lines_and_parabolas_to_the_window_ends():
    """Local-linear tracks keep a joint moving at constant speed where it is, up to the window's
    first and last frames, where the replicate-padded Gaussian lags behind it by centimetres;
    local-quadratic tracks do so for constant acceleration. Inside the window the local-linear
    track is the plain Gaussian of the same width."""
    cfg = CONFIGS["eld"]
    assert cfg.linear_scales and cfg.quadratic_scales
    bank = GaussianBank(cfg.smoothing_scales, 3, cfg.window, cfg.linear_scales, cfg.quadratic_scales)
    assert bank.n_scales == cfg.n_tracks
    plain = GaussianBank(cfg.linear_scales, 3, cfg.window)
    linear = slice(len(cfg.smoothing_scales), len(cfg.smoothing_scales) + len(cfg.linear_scales))
    quadratic = slice(linear.stop, None)
    t = torch.arange(cfg.window, dtype=torch.float32)[None, :, None]
    running = 2.9 * t + torch.tensor([10.0, 95.0, -40.0])  # cm: 3.5 m/s at 120 fps, on each axis
    out = bank(running)  # (1, frames, tracks, 3)
    assert torch.allclose(out[:, :, linear], running.unsqueeze(2).expand_as(out[:, :, linear]), atol=1e-3)
    lag = (plain(running)[0, 0, -1] - running[0, 0]).abs().max()  # the widest, at the first frame
    assert lag > 5.0, lag  # what the replicate padding does: over 5 cm
    throw = 0.02 * (t - 60.0) ** 2 - 1.5 * t  # constant acceleration
    quad = bank(throw)[:, :, quadratic]
    assert torch.allclose(quad, throw.unsqueeze(2).expand_as(quad), atol=2e-3)
    widest = max(cfg.linear_scales)
    inside = slice(int(3 * widest), cfg.window - int(3 * widest))
    torch.testing.assert_close(out[:, inside, linear], plain(running)[:, inside], atol=2e-3, rtol=0)
    # noise is still smoothed: a local-linear sigma-6 track keeps about a fifth of white noise
    torch.manual_seed(3)
    noise = torch.randn(64, cfg.window, 3)
    kept = bank(noise)[:, 20:100, bank.tracks.index((6.0, 1))].std() / noise.std()
    assert 0.1 < kept < 0.3, kept


def test_the_default_model_mixes_every_track_and_its_encoder_sees_every_residual():
    """The encoder sees every track's residual (12 x 66 inputs beside the pose, the mask and the rate);
    the mix chooses among all 12 tracks, its logits scaled by the gain."""
    cfg = CONFIGS["eld"]
    model = build(cfg).eval()
    first = next(m for m in model.encoder if isinstance(m, torch.nn.Linear))
    assert first.in_features == 3 * 22 + 22 + 1 + cfg.n_tracks * 66
    last = [m for m in model.decoder if isinstance(m, torch.nn.Linear)][-1]
    assert last.out_features == 66 + cfg.n_tracks * 22
    x = torch.randn(2, cfg.window, cfg.n_inputs) * 0.3
    assert model(x).shape == (2, cfg.window, 66)
    # the gain scales the logits: with the decoder's mix outputs set to one track's logit, the mix
    # takes that track (softmax(10 x 1) over 12 puts 99.9% on it) and the output is that track
    assert cfg.mix_gain == 10.0
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
        chosen = cfg.n_tracks - 1  # the widest local-quadratic
        last.bias[66 + chosen * 22 : 66 + (chosen + 1) * 22] = 1.0
        track = model.bank(x[..., :66])[:, :, chosen]
    torch.testing.assert_close(model(x), track, atol=2e-3 * track.abs().max().item(), rtol=0)


def test_the_inference_form_computes_the_same_function():
    """What is exported (gain folded into the decoder, logits per joint then track, weights spread by
    a matrix product) gives the trained model's output, for any mix the decoder chooses."""
    cfg = CONFIGS["eld"]
    torch.manual_seed(5)
    model = build(cfg).eval()
    with torch.no_grad():  # a decoder that prefers different tracks per joint and frame
        last = [m for m in model.decoder if isinstance(m, torch.nn.Linear)][-1]
        last.weight.normal_(0.0, 0.3)
    x = torch.randn(3, cfg.window, cfg.n_inputs) * 0.3
    folded = model.for_inference()
    with torch.no_grad():
        expected, got = model(x), folded(x)
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)
    assert not model.folded_mix  # the trained model is left as it was
    torch.testing.assert_close(model(x), expected)


def test_a_checkpoint_from_before_an_option_was_removed_loads_where_it_used_what_remains():
    values = {**CONFIGS["eld"].to_dict(), "fit_residual_inputs": True, "identity_track": False}
    assert ELDConfig.from_dict(values) == CONFIGS["eld"]
    with pytest.raises(ValueError, match="identity_track"):
        ELDConfig.from_dict({**values, "identity_track": True})


def test_smoothnet_is_one_mlp_along_time_shared_by_every_coordinate():
    """SmoothNet's layers (Linear(T, 512), three residual blocks 512 -> 256 -> 512, Linear(512, T)),
    and each coordinate's output depends on that coordinate's window alone, by the same function."""
    model = build(CONFIGS["smoothnet"]).eval()
    t = model.cfg.window
    linears = [m for m in model.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(t, 512), *[(512, 256), (256, 512)] * 3, (512, t)]
    slopes = [m.negative_slope for m in model.modules() if isinstance(m, torch.nn.LeakyReLU)]
    assert slopes == [0.1] + [0.2] * 6 and model.cfg.dropout == 0.5
    torch.manual_seed(0)
    x = torch.randn(2, t, 66)
    with torch.no_grad():
        out = model(x)
    moved = x.clone()
    moved[..., 5] += torch.randn(2, t)  # change one coordinate's window
    with torch.no_grad():
        changed = (model(moved) - out).abs().amax(dim=(0, 1))
        assert changed[5] > 1e-3 and float(changed[torch.arange(66) != 5].max()) == 0.0
        swapped = x[..., [7, 3]]  # the same function for every coordinate
        torch.testing.assert_close(model(swapped.repeat(1, 1, 33)), out[..., [7, 3]].repeat(1, 1, 33))
