import pytest
import torch

from fruitapp.segment.model import FCN8s, fold_batch_norm, parameter_count


@pytest.mark.parametrize("size", [(64, 64), (75, 101), (33, 47)])
def test_logits_match_any_input_size(size):
    torch.manual_seed(0)
    model = FCN8s(width=0.125).eval()
    image = torch.randint(0, 256, (1, 3, *size), dtype=torch.uint8)
    with torch.inference_mode():
        logits = model(FCN8s.normalize(image))
        prob = model.fruit_probability(logits)
    assert logits.shape == (1, 2, *size)
    assert prob.shape == (1, *size) and float(prob.min()) >= 0 and float(prob.max()) <= 1


def test_width_scales_the_parameter_count():
    small, larger = parameter_count(FCN8s(width=0.125)), parameter_count(FCN8s(width=0.25))
    assert 3.5 < larger / small < 4.5  # conv parameters grow with the square of the width
    with pytest.raises(ValueError, match="width must be in"):
        FCN8s(width=0)


def test_skip_connections_from_pool3_and_pool4_carry_gradient():
    torch.manual_seed(0)
    model = FCN8s(width=0.125)
    x = FCN8s.normalize(torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8))
    loss = model(x)[:, 1].mean()
    loss.backward()
    assert model.score_pool3.weight.grad.abs().sum() > 0
    assert model.score_pool4.weight.grad.abs().sum() > 0


def test_one_training_step_lowers_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    model = FCN8s(width=0.125)
    x = FCN8s.normalize(torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8))
    target = torch.zeros(2, 32, 32, dtype=torch.long)
    target[:, 8:20, 8:20] = 1
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(10):
        optimizer.zero_grad()
        loss = torch.nn.functional.cross_entropy(model(x), target)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[0] == pytest.approx(0.69, abs=0.1)  # starts near p = 0.5
    assert losses[-1] < 0.8 * losses[0]


def test_fast_probability_map_equals_softmax_of_full_logits():
    torch.manual_seed(0)
    model = FCN8s(width=0.125).eval()
    x = FCN8s.normalize(torch.randint(0, 256, (1, 3, 72, 100), dtype=torch.uint8))
    with torch.inference_mode():
        slow = model.fruit_probability(model(x))
        fast = model.fruit_probability_map(x)
    assert torch.allclose(slow, fast, atol=1e-5)


@pytest.mark.parametrize("size", [(64, 96), (61, 33), (7, 9)])
def test_strided_stem_gives_the_same_shapes_as_the_vgg_stem(size):
    x = torch.randn(1, 3, *size)
    vgg, strided = FCN8s(width=0.125).eval(), FCN8s(width=0.125, stem="strided").eval()
    with torch.inference_mode():
        assert strided(x).shape == vgg(x).shape == (1, 2, *size)
        assert strided.block1(x).shape == vgg.block1(x).shape
    with pytest.raises(ValueError, match="stem must be one of"):
        FCN8s(stem="resnet")


@pytest.mark.parametrize("stem", ["vgg", "strided"])
def test_folding_batch_norm_keeps_the_outputs_and_leaves_the_model_alone(stem):
    torch.manual_seed(0)
    model = FCN8s(width=0.125, stem=stem)
    model.train()
    for _ in range(3):  # batch statistics away from the initial 0 / 1
        model(torch.randn(2, 3, 64, 64) * 2 + 0.5)
    model.eval()
    folded = fold_batch_norm(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    x = torch.randn(1, 3, 72, 88)
    with torch.inference_mode():
        assert torch.allclose(folded(x), model(x), atol=1e-4)


def test_the_imagenet_encoder_loads_every_tensor_and_the_decoder_fuses_three_strides():
    from fruitapp.segment.lite import TAPS, LiteFCN8s, imagenet_to_fruitapp, imagenet_weights_path

    state = torch.load(imagenet_weights_path(), map_location="cpu", weights_only=True)
    model = LiteFCN8s()
    encoder_keys = {k for k in model.state_dict() if k.startswith(("stem.", "blocks."))}
    mapped = imagenet_to_fruitapp(state)
    assert set(mapped) == encoder_keys                 # every encoder tensor, nothing else
    model.load_imagenet()
    assert torch.equal(model.stem[0].weight, state["_conv_stem.weight"])
    assert torch.equal(model.blocks[15].body[6].weight, state["_blocks.15._project_conv.weight"])
    x = torch.randn(1, 3, 96, 128)
    strides = []
    h = model.stem(x)
    for i, block in enumerate(model.blocks):
        h = block(h)
        if i in TAPS.values():
            strides.append(x.shape[-1] // h.shape[-1])
    assert strides == [8, 16, 32]
    assert model.eval()(x).shape == (1, 2, 96, 128)


def test_a_pretrained_encoder_trains_at_a_lower_rate_than_its_decoder():
    from fruitapp.segment.lite import LiteFCN8s
    from fruitapp.segment.train import TrainConfig, parameter_groups

    model = LiteFCN8s(decoder_channels=16)
    config = TrainConfig(encoder="efficientnet-lite0", learning_rate=1e-3, encoder_lr_factor=0.3)
    encoder, decoder = parameter_groups(model, config)
    assert encoder["lr"] == pytest.approx(3e-4) and decoder["lr"] == 1e-3
    assert len(encoder["params"]) + len(decoder["params"]) == len(list(model.parameters()))
