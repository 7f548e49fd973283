"""Chapter III networks: published parameter counts, receptive fields, shapes, residual paths, registry."""
from __future__ import annotations

import pytest
import torch
from torch import Tensor, nn

from graspsr_lib.sr.networks import NETWORKS, build_network, count_parameters
from graspsr_lib.sr.networks.common import MeanShift, bicubic_upsample, upsampling_factors
from graspsr_lib.sr.networks.dncnn import dncnn
from graspsr_lib.sr.networks.dnresnet import dnresnet
from graspsr_lib.sr.networks.edsr import PUBLISHED_PARAMETERS_M, edsr, edsr_baseline, edsr_full
from graspsr_lib.sr.networks.edsr_pp import edsr_pp
from graspsr_lib.sr.networks.srcnn import srcnn
from graspsr_lib.sr.networks.vdsr import vdsr

TINY_EDSR = {"n_resblocks": 2, "n_feats": 8, "res_scale": 1.0}


def conv_params(c_in: int, c_out: int, k: int) -> int:
    return c_in * c_out * k * k + c_out


def random_image(*shape: int, seed: int = 0, dtype: torch.dtype = torch.float32) -> Tensor:
    return torch.rand(*shape, generator=torch.Generator().manual_seed(seed), dtype=dtype)


@pytest.mark.parametrize("scale", [2, 3, 4])
@pytest.mark.parametrize(
    ("model", "published_m"),
    [("baseline", {2: 1.37, 3: 1.55, 4: 1.52}), ("full", {2: 40.7, 3: 43.7, 4: 43.1})],
)
def test_edsr_parameter_counts_match_published(model: str, published_m: dict[int, float], scale: int) -> None:
    builder = edsr_baseline if model == "baseline" else edsr_full
    with torch.device("meta"):
        count = count_parameters(builder(scale))
    assert count / 1e6 == pytest.approx(published_m[scale], rel=0.01)
    assert PUBLISHED_PARAMETERS_M[(model, scale)] == published_m[scale]


def test_mean_shift_is_a_fixed_buffer() -> None:
    shift = MeanShift(-1)
    assert count_parameters(shift) == 0 and list(shift.parameters()) == []
    assert "shift" in shift.state_dict()
    x = random_image(1, 3, 4, 4)
    back = MeanShift(+1)(shift(x))
    torch.testing.assert_close(back, x)
    torch.testing.assert_close(shift(torch.zeros(1, 3, 1, 1)).flatten(), -torch.tensor([0.4488, 0.4371, 0.4040]))


def test_edsr_pp_variants_build_with_documented_counts() -> None:
    n = 256
    edsr_x2_without_upsampler = (
        conv_params(3, n, 3) + 32 * 2 * conv_params(n, n, 3) + conv_params(n, n, 3) + conv_params(n, 3, 3)
    )
    thesis = edsr_x2_without_upsampler + 4 * conv_params(n, n // 4, 1) + conv_params(2 * n, 4 * n, 3)
    authors = edsr_x2_without_upsampler + 3 * conv_params(n, n, 3) + conv_params(4 * n, 4 * n, 3)
    with torch.device("meta"):
        thesis_model = edsr_pp(2)
        authors_model = edsr_pp(2, variant="authors")
        full = count_parameters(edsr_full(2))
    assert (count_parameters(thesis_model), count_parameters(authors_model)) == (thesis, authors)
    assert (thesis, authors, full) == (43_154_691, 49_577_731, 40_729_603)
    assert thesis_model.bins == (1, 2, 3, 4) and authors_model.bins == (1, 2, 3)
    assert (thesis_model.variant, authors_model.variant) == ("thesis", "authors")


def edsr_receptive_radius_lr(n_resblocks: int) -> int:
    """LR-pixel radius of an x2 EDSR/EDSR-PP trunk without pooling: every conv is 3x3 (radius 1).

    head 1 + 2 per block + trunk conv 1 + upsampler conv 1 (LR) + tail conv 1 HR pixel (<= 1 LR pixel).
    """
    return 1 + 2 * n_resblocks + 1 + 1 + 1


def test_edsr_gradient_support_is_its_receptive_field() -> None:
    torch.manual_seed(0)
    model = edsr(2, **TINY_EDSR).eval()
    radius = edsr_receptive_radius_lr(TINY_EDSR["n_resblocks"])
    x = random_image(1, 3, 33, 33).requires_grad_(True)
    model(x)[0, :, 32, 32].sum().backward()
    assert x.grad is not None
    rows, cols = torch.nonzero(x.grad.abs().sum(dim=(0, 1)), as_tuple=True)
    assert max((rows - 16).abs().max(), (cols - 16).abs().max()) == radius


def corner_perturbation_change(model: nn.Module, size: int) -> tuple[float, float]:
    """Max |change| of the output near and far from LR pixel (0, 0) when that pixel is set to 1."""
    x = random_image(1, 3, size, size, dtype=torch.float64)
    perturbed = x.clone()
    perturbed[:, :, 0, 0] = 1.0 - x[:, :, 0, 0]
    with torch.no_grad():
        change = (model(perturbed) - model(x)).abs()
    half_hr = change.shape[-1] // 2
    return change[..., :4, :4].max().item(), change[..., half_hr:, half_hr:].max().item()


@pytest.mark.parametrize("variant", ["thesis", "authors"])
def test_far_pixel_changes_edsr_pp_but_not_edsr(variant: str) -> None:
    size = 40
    radius = edsr_receptive_radius_lr(TINY_EDSR["n_resblocks"])
    assert size // 2 > radius, "the far output region must lie outside EDSR's receptive field"
    torch.manual_seed(0)
    plain = edsr(2, **TINY_EDSR).double().eval()
    torch.manual_seed(0)
    pyramid = edsr_pp(2, **TINY_EDSR, variant=variant).double().eval()
    plain_near, plain_far = corner_perturbation_change(plain, size)
    pyramid_near, pyramid_far = corner_perturbation_change(pyramid, size)
    assert plain_near > 1e-3 and pyramid_near > 1e-3
    assert plain_far == 0.0
    assert pyramid_far > 1e-9


@pytest.mark.parametrize("scale", [2, 3, 4, 8])
def test_edsr_output_shape(scale: int) -> None:
    assert upsampling_factors(scale) == {2: (2,), 3: (3,), 4: (2, 2), 8: (2, 2, 2)}[scale]
    with torch.no_grad():
        out = edsr(scale, **TINY_EDSR)(random_image(2, 3, 5, 7))
    assert out.shape == (2, 3, 5 * scale, 7 * scale)


@pytest.mark.parametrize("variant", ["thesis", "authors"])
@pytest.mark.parametrize(("scale", "height", "width"), [(2, 7, 5), (2, 3, 3), (2, 1, 2), (3, 5, 4), (4, 3, 5)])
def test_edsr_pp_output_shape_on_odd_and_tiny_inputs(variant: str, scale: int, height: int, width: int) -> None:
    model = edsr_pp(scale, **TINY_EDSR, variant=variant).eval()
    with torch.no_grad():
        out = model(random_image(1, 3, height, width))
    assert out.shape == (1, 3, height * scale, width * scale)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize(
    "model",
    [
        srcnn(channels=(8, 4), kernels=(9, 1, 5)),
        vdsr(depth=4, width=8),
        dncnn(depth=4, width=8),
        dnresnet(n_resblocks=2, n_feats=8),
    ],
    ids=["srcnn", "vdsr", "dncnn", "dnresnet"],
)
def test_same_size_networks_keep_the_shape(model: nn.Module) -> None:
    with torch.no_grad():
        out = model.eval()(random_image(2, 3, 9, 6))
    assert out.shape == (2, 3, 9, 6)


@pytest.mark.parametrize(
    "model",
    [vdsr(depth=4, width=8), dncnn(depth=4, width=8), dnresnet(n_resblocks=2, n_feats=8)],
    ids=["vdsr", "dncnn", "dnresnet"],
)
def test_residual_networks_with_zero_last_layer_return_the_input(model: nn.Module) -> None:
    x = random_image(1, 3, 8, 8)
    with torch.no_grad():
        assert not torch.equal(model.eval()(x), x)
        nn.init.zeros_(model.tail.weight)
        nn.init.zeros_(model.tail.bias)
        assert torch.equal(model(x), x)


@pytest.mark.parametrize("builder", [lambda **k: dncnn(depth=4, width=8, **k),
                                     lambda **k: dnresnet(n_resblocks=2, n_feats=8, **k)], ids=["dncnn", "dnresnet"])
def test_identity_start_returns_the_input_until_trained(builder) -> None:
    x = random_image(1, 3, 8, 8)
    torch.manual_seed(0)
    model = builder(identity_start=True).eval()
    with torch.no_grad():
        assert torch.equal(model(x), x)
        torch.manual_seed(0)
        assert not torch.equal(builder().eval()(x), x)  # the default start is not the identity
    model.train()
    loss = (model(x) - x.flip(-1)).abs().mean()
    loss.backward()
    assert model.tail.weight.grad.abs().sum() > 0  # a zero tail still learns


def test_dncnn_and_dnresnet_structure() -> None:
    net = dncnn()
    convs = [m for m in net.modules() if isinstance(m, nn.Conv2d)]
    assert len(convs) == 17 and sum(isinstance(m, nn.BatchNorm2d) for m in net.modules()) == 15
    res = dnresnet()
    res_convs = [m for m in res.modules() if isinstance(m, nn.Conv2d)]
    assert res_convs[0].kernel_size == (7, 7) and res_convs[0].out_channels == 128
    assert len(res_convs) == 1 + 2 * 16 + 1
    assert sum(isinstance(m, nn.BatchNorm2d) for m in res.modules()) == 2 * 16
    assert {block.res_scale for block in res.body} == {0.1}


@pytest.mark.parametrize("builder", [edsr, edsr_pp])
def test_bicubic_residual_starts_at_bicubic(builder) -> None:
    x = random_image(1, 3, 6, 5)
    with torch.no_grad():
        skip = builder(2, **TINY_EDSR, bicubic_residual=True).eval()(x)
        plain = builder(2, **TINY_EDSR).eval()(x)
    torch.testing.assert_close(skip, bicubic_upsample(x, 2))
    assert (plain - bicubic_upsample(x, 2)).abs().max() > 1e-3


def test_registry_builds_by_name_and_rejects_unknowns() -> None:
    assert set(NETWORKS) == {"srcnn", "vdsr", "edsr", "edsr_baseline", "edsr_full", "edsr_pp", "dncnn", "dnresnet"}
    model = build_network("edsr", scale=3, n_resblocks=1, n_feats=4)
    assert model(random_image(1, 3, 2, 2)).shape == (1, 3, 6, 6)
    with pytest.raises(ValueError, match="unknown network 'edsr_xl'.*edsr_pp"):
        build_network("edsr_xl")
    with pytest.raises(TypeError, match=r"unknown parameter\(s\) \['n_blocks'\].*n_resblocks"):
        build_network("edsr", scale=2, n_blocks=4)
    with pytest.raises(TypeError, match="'edsr'.*scale"):
        build_network("edsr", n_feats=4)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: edsr(5), "scale must be 3 or a power of two"),
        (lambda: edsr(2, n_feats=0), "n_feats must be a positive integer"),
        (lambda: edsr_pp(2, variant="paper"), "variant must be one of"),
        (lambda: edsr_pp(2, bins=()), "bins must hold at least one"),
        (lambda: edsr_pp(2, bins=(1, 0)), "bins entry must be a positive integer"),
        (lambda: srcnn(kernels=(9, 5)), "3 kernel sizes"),
        (lambda: srcnn(kernels=(9, 2, 5)), "kernel_size must be odd"),
        (lambda: dncnn(depth=2), "depth must be >= 3"),
    ],
)
def test_bad_configuration_is_refused(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()


def test_bad_input_names_the_expected_shape() -> None:
    with pytest.raises(ValueError, match=r"EDSR expects a float tensor \(N, 3, H, W\).*\(3, 8, 8\)"):
        edsr(2, **TINY_EDSR)(random_image(3, 8, 8))
    with pytest.raises(ValueError, match="DnCNN expects.*torch.uint8"):
        dncnn(depth=3, width=4)(torch.zeros(1, 3, 4, 4, dtype=torch.uint8))


@pytest.mark.parametrize("name", ["srcnn", "vdsr"])
def test_bicubic_residual_starts_from_the_bicubic_input(name: str) -> None:
    kwargs = {"channels": (8, 4)} if name == "srcnn" else {"depth": 3, "width": 8}
    net = build_network(name, bicubic_residual=True, **kwargs).eval()
    x = torch.rand(1, 3, 12, 12)
    if name == "srcnn":  # its reconstruction layer starts at N(0, 0.001): within a fraction of a grey level
        assert 0 < float((net(x) - x).abs().mean()) < 0.5 / 255 and float((net(x) - x).abs().max()) < 2 / 255
    else:
        assert torch.equal(net(x), x)
    assert not torch.equal(build_network(name, **kwargs).eval()(x), x)


def test_vdsr_is_he_initialised() -> None:
    net = build_network("vdsr", depth=4, width=64)
    first = net.body[0].weight
    expected_std = (2.0 / (3 * 9)) ** 0.5
    assert abs(first.std().item() - expected_std) / expected_std < 0.2
