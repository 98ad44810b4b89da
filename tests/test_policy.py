"""policy.py: normalisation, the protocol check and the Flax adapter."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

import a3_jax
from a3_jax.policy import FlaxPolicy, FlowPolicy, Normalization, PolicyParams, normalization
from toy_policies import TargetPolicy


class TinyExpert(nn.Module):
    horizon: int = 5
    action_dim: int = 3

    def setup(self):
        self.embed = nn.Dense(8)
        self.out = nn.Dense(self.action_dim)

    def encode(self, obs):
        return self.embed(obs)

    def velocity(self, ctx, x_t, t):
        return self.out(jnp.tanh(x_t.sum(-1, keepdims=True) + ctx + t))

    def attention(self, ctx, x_t, t):
        return jax.nn.softmax(x_t @ x_t.T)[None]

    def __call__(self, obs, x_t, t):
        return self.velocity(self.encode(obs), x_t, t)


def test_normalization_round_trip_and_identity():
    norm = Normalization(jnp.array([1.0, -1.0]), jnp.array([2.0, 0.5]))
    a = jnp.array([[3.0, 0.0], [-1.0, 2.0]])
    np.testing.assert_allclose(norm.denormalize(norm.normalize(a)), a)
    np.testing.assert_allclose(norm.normalize(a), [[1.0, 2.0], [-1.0, 6.0]])
    ident = normalization(TargetPolicy(action_dim=2), None)
    np.testing.assert_array_equal(ident.normalize(a), a)


def test_flax_adapter_is_a_hashable_flow_policy_that_commit_accepts():
    module = TinyExpert()
    variables = module.init(jax.random.key(0), jnp.zeros(4), jnp.zeros((5, 3)), 0.5)
    norm = Normalization(jnp.zeros(3), jnp.full(3, 2.0))
    policy = FlaxPolicy(module, horizon=5, action_dim=3, attention_method="attention")
    params = PolicyParams(variables, norm)
    assert isinstance(policy, FlowPolicy)
    assert hash(policy) == hash(FlaxPolicy(TinyExpert(), 5, 3, attention_method="attention"))
    ctx = policy.encode(params, jnp.ones(4))
    v = policy.velocity(params, ctx, jnp.zeros((5, 3)), jnp.float32(0.3))
    np.testing.assert_allclose(v, module.apply(variables, jnp.ones(4), jnp.zeros((5, 3)), 0.3), rtol=1e-6)
    assert policy.attention(params, ctx, jnp.zeros((5, 3)), 0.3).shape == (1, 5, 5)
    assert not hasattr(FlaxPolicy(module, 5, 3), "attention")
    np.testing.assert_array_equal(policy.normalization(params).std, norm.std)
    out = a3_jax.commit(params, jnp.ones(4), jax.random.key(1), policy=policy)
    assert out.actions.shape == (5, 3) and 1 <= int(out.horizon) <= 5
