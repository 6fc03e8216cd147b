"""Reference values of the shared losses, computed with numpy from the formulas in
shared/notes/antmaze-and-agents-reference.md (sections 2.3 and 2.6), for
learn/tests/loss_fixtures.rs.

    python3 scripts/loss_fixtures.py > learn/tests/fixtures/losses.json

Only numpy is needed. The inputs are drawn from a fixed seed and stored with the outputs, so
the Rust test needs no random generator of its own.
"""
import json

import numpy as np

rng = np.random.default_rng(7)
n = 16


def expectile(adv, diff, tau):
    weight = np.where(adv >= 0, tau, 1 - tau)
    return float(np.mean(weight * diff**2))


def case(**arrays):
    return {k: np.asarray(v, dtype=np.float32).round(5).tolist() for k, v in arrays.items()}


# IVL double V (reference 2.3): target values at s and s', online values at s.
r = np.where(rng.random(n) < 0.2, 0.0, -1.0)
mask = (r != 0).astype(np.float64)
v_targ_s = rng.normal(-20, 5, (2, n))
v_targ_next = rng.normal(-19, 5, (2, n))
v_online = rng.normal(-20, 5, (2, n))
ivl = case(rewards=r, masks=mask, target_values=v_targ_s, target_next_values=v_targ_next, online_values=v_online)
gamma, tau = 0.99, 0.7
# Recompute from the rounded inputs the test reads.
rr, mm = np.array(ivl["rewards"]), np.array(ivl["masks"])
ts, tn, on = np.array(ivl["target_values"]), np.array(ivl["target_next_values"]), np.array(ivl["online_values"])
q = rr + gamma * mm * tn.min(axis=0)
adv = q - ts.mean(axis=0)
loss = sum(expectile(adv, rr + gamma * mm * tn[i] - on[i], tau) for i in range(2))
ivl.update(discount=gamma, expectile=tau, loss=loss, advantage_mean=float(adv.mean()))

# AWR (2.3): w = min(exp(beta * adv), 100), loss = -mean(w * log_prob).
awr = case(advantages=rng.normal(0, 1.5, n), log_probs=rng.normal(-3, 1, n))
a, lp = np.array(awr["advantages"]), np.array(awr["log_probs"])
beta = 3.0
awr.update(temperature=beta, loss=float(-np.mean(np.minimum(np.exp(beta * a), 100) * lp)))

# DDPG+BC (2.6): -mean(q) / (mean|q| + 1e-6) - alpha * mean(log_prob).
ddpg = case(q=rng.normal(-30, 10, n), log_probs=rng.normal(-5, 2, n))
qq, lp = np.array(ddpg["q"]), np.array(ddpg["log_probs"])
alpha = 0.3
ddpg.update(alpha=alpha, loss=float(-qq.mean() / (np.abs(qq).mean() + 1e-6) - alpha * lp.mean()))

# Length normalisation (2.2): z / |z| * sqrt(dim), rows of a 4 x 10 matrix.
norm = case(z=rng.normal(0, 2, (4, 10)))
z = np.array(norm["z"])
norm["normalized"] = (z / np.linalg.norm(z, axis=1, keepdims=True) * np.sqrt(10)).tolist()

print(json.dumps({"ivl": ivl, "awr": awr, "ddpg_bc": ddpg, "length_normalize": norm}, indent=1))
