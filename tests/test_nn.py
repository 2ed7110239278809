"""Every backward pass against centred finite differences in float64 (expected error ~1e-8; we
require < 1e-6), and the contract around it: accumulate, param_grads=False, state, target updates."""

import numpy as np
import pytest

from tinyrl.gradcheck import GradcheckError, check_loss, check_module, rel_error
from tinyrl.losses import huber_loss, mse_loss, policy_loss
from tinyrl.nn import MLP, BatchNorm1d, LayerNorm, Linear, Module, ReLU, Tanh, clone, hard_update, soft_update

F64 = np.float64
TOL = 1e-6


def off_kink(rng, shape, margin=0.1):
    """Standard normal values pushed at least `margin` away from 0 (ReLU's kink)."""
    x = rng.standard_normal(shape)
    return np.where(np.abs(x) < margin, x + margin * np.sign(x + 1e-12), x)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def test_linear(rng):
    errs = check_module(Linear(5, 3, rng=rng, dtype=F64), rng.standard_normal((4, 5)), tol=TOL)
    assert set(errs) == {"W", "b", "input0"} and max(errs.values()) < TOL


def test_linear_q_head_broadcast_path(rng):
    """out = 1 takes the broadcasting branch of backward; it must give the same gradient."""
    assert max(check_module(Linear(7, 1, rng=rng, dtype=F64), rng.standard_normal((5, 7))).values()) < TOL


def test_relu_and_tanh(rng):
    assert check_module(ReLU(), off_kink(rng, (4, 6)))["input0"] < TOL
    assert check_module(Tanh(), rng.standard_normal((4, 6)))["input0"] < TOL


def test_layernorm(rng):
    m = LayerNorm(6, dtype=F64)
    m.params["gamma"][:] = rng.uniform(0.5, 1.5, 6)
    m.params["beta"][:] = rng.standard_normal(6)
    assert max(check_module(m, rng.standard_normal((4, 6)) * 3 + 1).values()) < TOL


def test_batchnorm_train_mode(rng):
    m = BatchNorm1d(6, dtype=F64)
    m.params["gamma"][:] = rng.uniform(0.5, 1.5, 6)
    assert max(check_module(m, rng.standard_normal((5, 6)) * 2 + 0.5).values()) < TOL


def test_batchnorm_eval_mode(rng):
    m = BatchNorm1d(6, dtype=F64)
    m.buffers["running_mean"][:] = rng.standard_normal(6)
    m.buffers["running_var"][:] = rng.uniform(0.5, 2.0, 6)
    m.eval()
    assert max(check_module(m, rng.standard_normal((3, 6))).values()) < TOL


def test_batchnorm_running_statistics(rng):
    m = BatchNorm1d(3, momentum=0.1, dtype=F64)
    x = rng.standard_normal((8, 3)) * 2 + 5
    m.forward(x)
    np.testing.assert_allclose(m.buffers["running_mean"], 0.9 * 0 + 0.1 * x.mean(0), rtol=1e-12)
    np.testing.assert_allclose(m.buffers["running_var"], 0.9 * 1 + 0.1 * x.var(0, ddof=1), rtol=1e-12)
    m.eval()
    y = m.forward(x)
    expect = (x - m.buffers["running_mean"]) / np.sqrt(m.buffers["running_var"] + m.eps)
    np.testing.assert_allclose(y, expect, rtol=1e-12)


def test_batchnorm_refuses_single_row_in_train_mode():
    with pytest.raises(ValueError, match="at least 2 rows"):
        BatchNorm1d(3).forward(np.zeros((1, 3), np.float32))


@pytest.mark.parametrize("sizes,activation,out_act,norm", [
    ([3, 1], "relu", None, None),                      # a single Linear
    ([7, 11, 2], "relu", None, None),
    ([7, 11, 13, 3], "relu", "tanh", None),            # an actor
    ([5, 9, 8, 7, 4], "tanh", None, None),             # deeper, tanh hidden
    ([7, 11, 13, 3], "relu", "tanh", "batch"),         # a batch-norm actor, as in the DDPG paper
    ([7, 11, 13, 1], "relu", None, "layer"),
])
def test_mlp(rng, sizes, activation, out_act, norm):
    m = MLP(sizes, activation=activation, output_activation=out_act, norm=norm, rng=rng, dtype=F64)
    errs = check_module(m, rng.standard_normal((6, sizes[0])))
    assert len(errs) == len(m.params) + 1 and max(errs.values()) < TOL


@pytest.mark.parametrize("join_at", [0, 1, 2])
def test_critic_with_action_joined(rng, join_at):
    """Q(s, a) with a at the input (TD3), at layer 2 (DDPG paper) or later; grads for s and for a."""
    m = MLP([7, 11, 13, 1], join_at=join_at, join_dim=3, rng=rng, dtype=F64)
    assert m.layers[m.join_layer].params["W"].shape[0] == [7, 11, 13][join_at] + 3
    errs = check_module(m, rng.standard_normal((6, 7)), rng.uniform(-1, 1, (6, 3)))
    assert {"input0", "input1"} <= set(errs) and max(errs.values()) < TOL


def test_gradcheck_catches_a_wrong_backward(rng):
    """A check that cannot fail proves nothing: break a backward and the check must say where."""
    class BadTanh(Tanh):
        def backward(self, grad_out, param_grads=True, input_grad=True):
            return grad_out * (1 - self.y)          # wrong local derivative
    with pytest.raises(GradcheckError, match=r"'input 0' is wrong at index \(\d+, \d+\): analytic"):
        check_module(BadTanh(), rng.standard_normal((3, 4)))

    lin = Linear(4, 2, rng=rng, dtype=F64)
    original = Linear.backward

    def bad(self, g, param_grads=True, input_grad=True):
        out = original(self, g, param_grads, input_grad)
        self.grads["b"] *= 2                      # wrong bias gradient
        return out
    lin.backward = bad.__get__(lin)
    with pytest.raises(GradcheckError, match="gradient of 'b'"):
        check_module(lin, rng.standard_normal((3, 4)))


def test_gradcheck_refuses_float32(rng):
    with pytest.raises(TypeError, match="float64"):
        check_module(Linear(3, 2, rng=rng), rng.standard_normal((2, 3)).astype(np.float32))


def test_losses(rng):
    pred, y = rng.standard_normal((9, 1)), rng.standard_normal((9, 1))
    assert check_loss(mse_loss, pred, y) < TOL
    assert check_loss(huber_loss, pred * 3, y) < TOL
    assert check_loss(lambda q: policy_loss(q), pred) < TOL
    loss, _ = mse_loss(pred, y)
    assert loss == pytest.approx(np.mean((pred - y) ** 2), rel=1e-12)
    with pytest.raises(ValueError, match="differ"):
        mse_loss(pred, y[:, 0])                     # (N, 1) vs (N,) would broadcast to (N, N)


def test_backward_accumulates_and_zero_grad_clears(rng):
    m = MLP([4, 5, 2], rng=rng, dtype=F64)
    x, g = rng.standard_normal((3, 4)), rng.standard_normal((3, 2))
    m.zero_grad()
    m.forward(x)
    m.backward(g)
    once = {k: v.copy() for k, v in m.grads.items()}
    m.forward(x)
    m.backward(g)
    for k in once:
        np.testing.assert_allclose(m.grads[k], 2 * once[k], rtol=1e-12)
    m.zero_grad()
    assert all(np.all(v == 0) for v in m.grads.values())


def test_param_grads_false_leaves_grads_untouched(rng):
    m = MLP([4, 6, 1], join_at=0, join_dim=2, rng=rng, dtype=F64)
    m.zero_grad()
    m.forward(rng.standard_normal((3, 4)), rng.standard_normal((3, 2)))
    _, da = m.backward(np.ones((3, 1)), param_grads=False)
    assert da.shape == (3, 2)
    assert all(np.all(v == 0) for v in m.grads.values())


def test_input_grad_false_returns_none_and_same_param_grads(rng):
    m = MLP([4, 6, 1], join_at=1, join_dim=2, rng=rng, dtype=F64)
    x, a, g = rng.standard_normal((3, 4)), rng.standard_normal((3, 2)), rng.standard_normal((3, 1))
    m.zero_grad()
    m.forward(x, a)
    m.backward(g)
    full = {k: v.copy() for k, v in m.grads.items()}
    m.zero_grad()
    m.forward(x, a)
    assert m.backward(g, input_grad=False) is None
    for k in full:
        np.testing.assert_array_equal(m.grads[k], full[k])


def test_float32_by_default_and_float64_on_request(rng):
    m = MLP([3, 4, 2], rng=rng)
    assert all(p.dtype == np.float32 for p in m.params.values())
    assert m.forward(np.ones((2, 3), np.float32)).dtype == np.float32
    assert all(p.dtype == np.float64 for p in MLP([3, 4, 2], dtype=F64).params.values())


def test_init_rules(rng):
    m = MLP([100, 400, 300, 4], init="ddpg", rng=rng)
    first = m.layers[0].params["W"]
    last = [layer for layer in m.layers if isinstance(layer, Linear)][-1].params["W"]
    assert np.abs(first).max() <= 1 / np.sqrt(100) and np.abs(first).max() > 0.9 / np.sqrt(100)
    assert np.abs(last).max() <= 3e-3 and np.abs(last).max() > 2.5e-3
    pt = [layer for layer in MLP([100, 400, 300, 4], init="pytorch", rng=rng).layers if isinstance(layer, Linear)][-1]
    assert np.abs(pt.params["W"]).max() > 0.9 / np.sqrt(300)
    with pytest.raises(ValueError, match="unknown init"):
        MLP([3, 2], init="xavier")


def test_save_load_roundtrip_exact(tmp_path, rng):
    m = MLP([5, 7, 3], norm="batch", rng=rng)
    m.forward(rng.standard_normal((4, 5)).astype(np.float32))           # move the running statistics
    m.save(tmp_path / "m.npz")
    other = MLP([5, 7, 3], norm="batch", rng=np.random.default_rng(99))
    other.load(tmp_path / "m.npz")
    for k, v in m.state.items():
        np.testing.assert_array_equal(other.state[k], v)
    with pytest.raises(ValueError, match="shape"):
        MLP([5, 8, 3], norm="batch").load(tmp_path / "m.npz")


def test_hard_and_soft_update_exact(rng):
    src, tgt = MLP([3, 4, 2], rng=rng, dtype=F64), MLP([3, 4, 2], rng=np.random.default_rng(7), dtype=F64)
    before = tgt.state_dict()
    tau = 0.005
    soft_update(tgt, src, tau)
    for k in before:
        np.testing.assert_array_equal(tgt.state[k], (1 - tau) * before[k] + tau * src.state[k])
    hard_update(tgt, src)
    for k in before:
        np.testing.assert_array_equal(tgt.state[k], src.state[k])
    c = clone(src)
    c.params["0.W"] += 1
    assert not np.array_equal(c.params["0.W"], src.params["0.W"])     # a clone is independent


def test_mlp_keeps_params_and_grads_in_one_buffer_and_clones_keep_their_own(rng):
    """nn.pack: every parameter (and gradient) of an MLP is a view of one flat buffer, shared with the
    layer that uses it; a clone (a target network) is tied to buffers of its own, not to the source's."""
    net = MLP([3, 5, 4, 2], norm="batch", rng=rng, dtype=F64)
    for mlp in (net, clone(net)):
        assert mlp.flat_params.size == mlp.num_params() == sum(p.size for p in mlp.params.values())
        for j, layer in enumerate(mlp.layers):
            for k in layer.params:
                assert layer.params[k] is mlp.params[f"{j}.{k}"] and layer.grads[k] is mlp.grads[f"{j}.{k}"]
                assert np.shares_memory(layer.params[k], mlp.flat_params)
                assert np.shares_memory(layer.grads[k], mlp.flat_grads)
    c = clone(net)
    np.testing.assert_array_equal(c.flat_params, net.flat_params)
    assert not np.shares_memory(c.flat_params, net.flat_params)
    c.flat_params += 1.0                                    # through the buffer, seen by the layers
    np.testing.assert_array_equal(c.layers[0].params["W"], net.layers[0].params["W"] + 1.0)
    c.forward(rng.standard_normal((6, 3)))
    c.backward(np.ones((6, 2)))
    assert np.any(c.flat_grads != 0) and not np.any(net.flat_grads)
    c.zero_grad()
    assert not np.any(c.flat_grads) and all(not np.any(g) for g in c.grads.values())


def test_soft_update_of_packed_and_unpacked_modules_agree_with_buffers(rng):
    """One operation on the flat buffer, plus the batch-norm running statistics one by one, gives the
    same numbers as the array-by-array average of two unpacked modules."""
    src, tgt = MLP([3, 4, 2], norm="batch", rng=rng, dtype=F64), MLP([3, 4, 2], norm="batch", rng=rng, dtype=F64)
    src.forward(rng.standard_normal((8, 3)))                 # running statistics move away from 0 and 1
    plain_src, plain_tgt = Module(), Module()                # the same arrays, not packed
    for plain, mlp in ((plain_src, src), (plain_tgt, tgt)):
        plain.params = {k: v.copy() for k, v in mlp.params.items()}
        plain.buffers = {k: v.copy() for k, v in mlp.buffers.items()}
    soft_update(tgt, src, 0.3)
    soft_update(plain_tgt, plain_src, 0.3)
    for k, v in plain_tgt.state.items():
        np.testing.assert_array_equal(tgt.state[k], v)
    assert not np.array_equal(tgt.buffers["1.running_mean"], np.zeros(4))


def test_rel_error():
    assert rel_error([1.0, 2.0], [1.0, 2.0]) == 0
    assert rel_error([1.0], [-1.0]) == 1
