"""PC3D must be PYSKL's keypoint SlowOnly-R50 and run in the layouts later work relies on."""

import pytest
from skobj_ros.networks.pc3d import count_parameters, PC3D
import torch

torch.set_num_threads(1)


def _small(in_channels=24, num_classes=5, base_channels=8, seed=0):
    torch.manual_seed(seed)
    model = PC3D(in_channels, num_classes, base_channels=base_channels, stage_blocks=(1, 1, 1))
    # Training init zeroes each block's last BN; perturb so every branch matters.
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm3d):
                m.weight.uniform_(0.5, 1.0)
                m.running_mean.normal_(0, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    return model.eval()


def test_full_model_has_pyskl_parameter_count():
    # PYSKL's slowonly_r50 keypoint backbone + I3DHead with 24 input channels, 33 classes.
    assert count_parameters(PC3D(24, 33)) == 2_021_985


def test_full_model_layout_matches_pyskl_names_and_strides():
    model = PC3D(17, 120)
    sd = model.state_dict()
    assert tuple(sd['backbone.conv1.conv.weight'].shape) == (32, 17, 1, 7, 7)
    # Only the inflated stages (2 and 3) have temporal kernels, in their first conv.
    assert tuple(sd['backbone.layer1.0.conv1.conv.weight'].shape) == (32, 32, 1, 1, 1)
    assert tuple(sd['backbone.layer1.0.downsample.conv.weight'].shape) == (128, 32, 1, 1, 1)
    assert tuple(sd['backbone.layer2.0.conv1.conv.weight'].shape) == (64, 128, 3, 1, 1)
    assert tuple(sd['backbone.layer3.2.conv1.conv.weight'].shape) == (128, 512, 3, 1, 1)
    assert tuple(sd['backbone.layer3.0.downsample.conv.weight'].shape) == (512, 256, 1, 1, 1)
    assert tuple(sd['cls_head.fc_cls.weight'].shape) == (120, 512)
    assert len([k for k in sd if k.endswith('conv.weight')]) == 1 + 3 * 13 + 3
    assert model.backbone.layer3[0].conv2.conv.stride == (2, 2, 2)
    assert model.backbone.layer2[0].conv2.conv.stride == (1, 2, 2)
    assert model.backbone.layer2[0].conv1.conv.stride == (1, 1, 1)


def test_init_follows_pyskl():
    model = PC3D(24, 33, base_channels=8)
    block = model.backbone.layer2[0]
    assert torch.all(block.conv3.bn.weight == 0)
    assert torch.all(block.conv1.bn.weight == 1)
    fc = model.cls_head.fc_cls
    assert torch.all(fc.bias == 0)
    assert 0.005 < fc.weight.std().item() < 0.015
    conv = model.backbone.conv1.conv.weight  # kaiming fan_out: std = sqrt(2 / (8 * 49))
    assert abs(conv.std().item() / (2 / (8 * 49)) ** 0.5 - 1) < 0.2


@pytest.mark.parametrize('base_channels,shape', [
    (8, (2, 24, 8, 32, 32)),
    (16, (1, 24, 24, 32, 32)),
    (8, (1, 17, 48, 64, 64)),
    (8, (2, 7, 9, 40, 36)),
])
def test_forward_shapes(base_channels, shape):
    model = PC3D(shape[1], 11, base_channels=base_channels, stage_blocks=(1, 2, 1)).eval()
    with torch.no_grad():
        out = model(torch.rand(shape))
    assert out.shape == (shape[0], 11)
    assert torch.isfinite(out).all()


def test_backbone_downsamples_8x_in_space_2x_in_time():
    model = PC3D(24, 3, base_channels=8, stage_blocks=(1, 1, 1)).eval()
    with torch.no_grad():
        feat = model.backbone(torch.rand(1, 24, 48, 56, 56))
    assert feat.shape == (1, 8 * 4 * 4, 24, 7, 7)


def test_channels_last_3d_matches_contiguous():
    model = _small()
    x = torch.rand(2, 24, 8, 32, 32)
    with torch.no_grad():
        ref = model(x)
        model_cl = model.to(memory_format=torch.channels_last_3d)
        out = model_cl(x.to(memory_format=torch.channels_last_3d))
    assert ref.abs().max() > 1e-3  # outputs are not trivially zero
    torch.testing.assert_close(out, ref, atol=1e-4, rtol=1e-4)


def test_bf16_autocast_runs_and_stays_close():
    model = _small()
    x = torch.rand(1, 24, 8, 32, 32)
    with torch.no_grad():
        ref = model(x)
        with torch.autocast('cpu', dtype=torch.bfloat16):
            out = model(x.to(memory_format=torch.channels_last_3d))
    assert out.shape == ref.shape
    assert torch.isfinite(out.float()).all()
    torch.testing.assert_close(out.float(), ref, atol=0.1 * ref.abs().max().item(), rtol=0.1)


def test_output_depends_on_input_and_dropout_only_in_training():
    model = _small()
    a, b = torch.rand(1, 24, 8, 32, 32), torch.rand(1, 24, 8, 32, 32)
    with torch.no_grad():
        assert not torch.allclose(model(a), model(b))
        torch.testing.assert_close(model(a), model(a), atol=0, rtol=0)  # eval: deterministic
        model.train()
        assert not torch.allclose(model(a), model(a))  # dropout is active


def test_backward_reaches_the_stem():
    model = PC3D(24, 4, base_channels=8, stage_blocks=(1, 1, 1)).train()
    loss = model(torch.rand(2, 24, 8, 32, 32)).logsumexp(dim=1).mean()
    loss.backward()
    assert model.backbone.conv1.conv.weight.grad.abs().sum() > 0
