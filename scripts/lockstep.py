"""Issue 18's step-level check: OGBench's own agent and waymark's from the same initial parameters on
the same batches, update by update (`scripts/lockstep.sh` runs the three steps).

  lockstep.py prepare --agent hiql|gcivl|gcbc|crl|qrl --dataset X.npz --steps N --seed S --out DIR [--batch 256] [--hidden 256,256]
                      [--batches FILE]
      OGBench's agent is created as `reference.py train` creates it; N batches are drawn by its own
      sampler (or read from FILE, e.g. waymark's sampler's, `lockstep sample`); writes DIR/batches.npz
      (each field stacked, N * batch rows), DIR/init.safetensors (its initial parameters under
      waymark's checkpoint names, Adam's moments zero), and DIR/ogbench.jsonl (the metrics of each of
      its N updates on those batches).
  lockstep.py compare DIR [--agent hiql]
      prints the two runs' metrics side by side (DIR/waymark.jsonl is the waymark example's).
  lockstep.py stats A.npz B.npz
      the two batch files' goal statistics side by side, each with its standard error.

Run it with the OGBench reference venv's python (`../shared/tools/ogbench-reference/setup.sh`).
"""
import argparse, json, os, struct, sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REFERENCE = os.path.join(HERE, "..", "..", "shared", "tools", "ogbench-reference")

# Where each waymark network's flat parameter vector comes from in OGBench's parameter tree, per
# agent: (waymark name, OGBench module path, ensemble member or None, layout: a LayerNorm MLP's
# Dense/LayerNorm layers, a GCActor's actor_net then mean_net, or a scalar), and which of them Adam
# updates.
VALUES = [
    ("value.0", ("modules_value", "value_net"), 0, "layer_norm_mlp"),
    ("value.1", ("modules_value", "value_net"), 1, "layer_norm_mlp"),
    ("value_target.0", ("modules_target_value", "value_net"), 0, "layer_norm_mlp"),
    ("value_target.1", ("modules_target_value", "value_net"), 1, "layer_norm_mlp"),
]
NETWORKS = {
    "hiql": [("value.goal_rep", ("modules_goal_rep", "layers_0"), None, "layer_norm_mlp"), *VALUES,
             ("low_actor.mean", ("modules_low_actor",), None, "actor"),
             ("high_actor.mean", ("modules_high_actor",), None, "actor")],
    "gcivl": [*VALUES, ("actor.mean", ("modules_actor",), None, "actor")],
    "gcbc": [("actor.mean", ("modules_actor",), None, "actor")],
    "crl": [(f"critic.{part}.{i}", ("modules_critic", part), i, "layer_norm_mlp") for part in ("phi", "psi") for i in (0, 1)]
           + [("actor.mean", ("modules_actor",), None, "actor")],
    "qrl": [("value.phi", ("modules_value", "phi"), None, "layer_norm_mlp"),
            ("value.mix_logit", ("modules_value", "alpha", "value"), None, "scalar"),
            ("lambda.log", ("modules_lam", "log_value"), None, "scalar"),
            ("dynamics", ("modules_dynamics",), None, "layer_norm_mlp"),
            ("actor.mean", ("modules_actor",), None, "actor")],
}
OPTIMISED = {
    "hiql": ["value.goal_rep", "value.0", "value.1", "low_actor.mean", "high_actor.mean"],
    "gcivl": ["value.0", "value.1", "actor.mean"],
    "gcbc": ["actor.mean"],
    "crl": ["critic.phi.0", "critic.phi.1", "critic.psi.0", "critic.psi.1", "actor.mean"],
    "qrl": ["value.phi", "value.mix_logit", "lambda.log", "dynamics", "actor.mean"],
}
BATCH_FIELDS = ["observations", "next_observations", "actions", "value_goals", "actor_goals", "rewards", "masks"]
HIERARCHY_FIELDS = ["low_actor_goals", "high_actor_goals", "high_actor_targets"]


def flat_network(module, member, kind):
    """One network's parameters in waymark's flat order (`MlpSpec::param_names`)."""
    pick = (lambda a: np.asarray(a)[member]) if member is not None else np.asarray
    parts = []
    if kind == "scalar":
        parts = [pick(module).reshape(1)]
    elif kind == "layer_norm_mlp":
        dense = sorted((k for k in module if k.startswith("Dense_")), key=lambda k: int(k.split("_")[1]))
        for i, name in enumerate(dense):
            parts += [pick(module[name]["kernel"]), pick(module[name]["bias"])]
            if i + 1 < len(dense):
                parts += [pick(module[f"LayerNorm_{i}"]["scale"]), pick(module[f"LayerNorm_{i}"]["bias"])]
    else:  # a GCActor: actor_net's Dense layers, then mean_net
        net = module["actor_net"]
        for name in sorted(net, key=lambda k: int(k.split("_")[1])):
            parts += [pick(net[name]["kernel"]), pick(net[name]["bias"])]
        parts += [pick(module["mean_net"]["kernel"]), pick(module["mean_net"]["bias"])]
    return np.concatenate([p.astype(np.float32).ravel() for p in parts])


def write_safetensors(path, tensors, metadata):
    """A safetensors file (f32 tensors) without the safetensors package."""
    header, offset, blobs = {"__metadata__": metadata}, 0, []
    for name, array in tensors:
        data = np.ascontiguousarray(array, dtype="<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(array.shape), "data_offsets": [offset, offset + len(data)]}
        offset += len(data)
        blobs.append(data)
    text = json.dumps(header).encode()
    text += b" " * (-len(text) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text + b"".join(blobs))


def prepare(a):
    sys.path.insert(0, REFERENCE)
    import jax
    import reference
    from agents import agents

    if a.agent not in NETWORKS:
        sys.exit(f"lockstep.py knows the parameter layouts of {', '.join(NETWORKS)}, not {a.agent}")
    fields = BATCH_FIELDS + (HIERARCHY_FIELDS if a.agent == "hiql" else [])
    hidden = tuple(int(x) for x in a.hidden.split(","))
    config = reference.make_config(a.agent, [], a.batch, hidden)
    train, _ = reference.load(a.dataset, config)
    np.random.seed(a.seed)
    example = train.sample(1)
    agent = agents[config["agent_name"]].create(a.seed, example["observations"], example["actions"], config)
    os.makedirs(a.out, exist_ok=True)

    params = jax.device_get(agent.network.params)
    tensors = []
    for name, path, member, kind in NETWORKS[a.agent]:
        module = params
        for key in path:
            module = module[key]
        tensors.append((name, flat_network(module, member, kind)))
    sizes = dict((n, t.size) for n, t in tensors)
    tensors.append(("adam.step", np.zeros(2, np.float32)))
    for name in OPTIMISED[a.agent]:
        tensors += [(f"adam.{name}.m", np.zeros(sizes[name], np.float32)), (f"adam.{name}.v", np.zeros(sizes[name], np.float32))]
    write_safetensors(os.path.join(a.out, "init.safetensors"), tensors, {"step": "0", "agent": a.agent})

    size = config["batch_size"]
    if a.batches:
        given = np.load(a.batches)
        arrays = {k: given[k] for k in fields}
        if len(arrays["observations"]) < a.steps * size:
            sys.exit(f"{a.batches} holds {len(arrays['observations']) // size} batches of {size}, not {a.steps}")
        batches = [{k: v[i * size:(i + 1) * size].squeeze() if v.shape[1] == 1 else v[i * size:(i + 1) * size]
                    for k, v in arrays.items()} for i in range(a.steps)]
    else:
        batches = [train.sample(size) for _ in range(a.steps)]
        for b in batches:
            if "actor_goals" not in b:  # HGCDataset has none; HIQL reads none
                b["actor_goals"] = b["high_actor_goals"]
    np.savez(os.path.join(a.out, "batches.npz"),
             **{k: np.concatenate([np.asarray(b[k], np.float32).reshape(len(b[k]), -1) for b in batches]) for k in fields})

    with open(os.path.join(a.out, "ogbench.jsonl"), "w") as log:
        for step, batch in enumerate(batches, 1):
            agent, info = agent.update(batch)
            log.write(json.dumps({"step": step, **{k: float(v) for k, v in info.items()}}) + "\n")
    print(f"wrote {a.out}: {a.steps} batches of {config['batch_size']}, the initial parameters, OGBench's metrics")


# The same quantity under each implementation's metric name, per agent.
VALUE_PAIRS = [("value loss", "value/value_loss", "value/loss"), ("mean V(s, g)", "value/v_mean", "value/mean")]
PAIRS = {
    "hiql": [*VALUE_PAIRS,
             ("low actor loss", "low_actor/actor_loss", "low_actor/loss"),
             ("low actor advantage", "low_actor/adv", "low_actor/advantage"),
             ("high actor loss", "high_actor/actor_loss", "high_actor/loss"),
             ("high actor advantage", "high_actor/adv", "high_actor/advantage")],
    "gcivl": [*VALUE_PAIRS, ("actor loss", "actor/actor_loss", "actor/loss"), ("actor advantage", "actor/adv", "actor/advantage")],
    "gcbc": [("actor loss", "actor/actor_loss", "actor/loss")],
    "crl": [("critic loss", "critic/contrastive_loss", "critic/loss"),
            ("logits of positives", "critic/logits_pos", "critic/logits_pos"),
            ("logits of negatives", "critic/logits_neg", "critic/logits_neg"),
            ("categorical accuracy", "critic/categorical_accuracy", "critic/categorical_accuracy"),
            ("actor loss", "actor/actor_loss", "actor/loss"),
            ("Q of the policy's action", "actor/q_mean", "actor/q_pi")],
    "qrl": [("value loss", "value/value_loss", "value/loss"),
            ("mean d of random pairs", "value/d_neg_mean", "value/d_neg_mean"),
            ("mean d of transitions", "value/d_pos_mean", "value/d_pos_mean"),
            ("lambda", "value/lam", "value/lambda"),
            ("dynamics loss", "dynamics/dynamics_loss", "dynamics/loss"),
            ("actor loss", "actor/actor_loss", "actor/loss"),
            ("Q of the policy's action", "actor/q_mean", "actor/q_pi")],
}


def compare(a):
    pairs = PAIRS[a.agent]
    rows = {}
    for impl in ("ogbench", "waymark"):
        with open(os.path.join(a.dir, f"{impl}.jsonl")) as f:
            rows[impl] = [json.loads(line) for line in f]
    steps = min(len(rows["ogbench"]), len(rows["waymark"]))
    marks = sorted({s for s in (1, 2, 10, 100, 1000, 2000, 5000, 10000, steps) if s <= steps})
    missing = [w for _, o, w in pairs if w not in rows["waymark"][0]] + [o for _, o, w in pairs if o not in rows["ogbench"][0]]
    if missing:
        sys.exit(f"metrics missing: {missing}; waymark has {sorted(rows['waymark'][0])}")
    print("| step | " + " | ".join(f"{label} (OGBench / waymark)" for label, _, _ in pairs) + " |")
    print("|---" * (len(pairs) + 1) + "|")
    for s in marks:
        o, w = rows["ogbench"][s - 1], rows["waymark"][s - 1]
        print(f"| {s} | " + " | ".join(f"{o[ok]:.5g} / {w[wk]:.5g}" for _, ok, wk in pairs) + " |")
    print()
    for label, ok, wk in pairs:
        o = np.array([r[ok] for r in rows["ogbench"][:steps]])
        w = np.array([r[wk] for r in rows["waymark"][:steps]])
        rel = np.abs(w - o) / np.maximum(np.abs(o), 1e-12)
        last = slice(max(0, steps - steps // 10), steps)
        print(f"{label}: relative difference at step 1 {rel[0]:.2e}, largest over the first 10 {rel[:10].max():.2e}; "
              f"mean over the last tenth: OGBench {o[last].mean():.5g}, waymark {w[last].mean():.5g}")


def stats(a):
    """Goal statistics of batch files: what a sampler's goal mixture makes of one dataset."""
    def measures(path):
        b = np.load(path)
        xy = lambda k: b[k][:, :2]
        obs = xy("observations")
        distance = lambda k: np.linalg.norm(xy(k) - obs, axis=1)
        # A hierarchical batch's `actor_goals` are a stand-in (OGBench's HGCDataset draws none).
        goals = HIERARCHY_FIELDS if "high_actor_goals" in b.files else ["actor_goals"]
        return {
            "value goal reached (mask 0)": (b["masks"].ravel() == 0),
            "value goal distance (m)": distance("value_goals"),
            **{f"{k.replace('_', ' ')[:-1]} distance (m)": distance(k) for k in goals},
            "next-state step (m)": distance("next_observations"),
        }
    first, second = measures(a.files[0]), measures(a.files[1])
    print(f"| measure | {a.files[0]} | {a.files[1]} |\n|---|---|---|")
    for name in first:
        cell = lambda x: f"{x.mean():.4f} ± {x.std() / np.sqrt(len(x)):.4f}"
        print(f"| {name} | {cell(first[name])} | {cell(second[name])} |")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    pp = sub.add_parser("prepare")
    pp.add_argument("--agent", default="hiql", choices=sorted(NETWORKS))
    pp.add_argument("--dataset", required=True)
    pp.add_argument("--steps", type=int, default=2000)
    pp.add_argument("--seed", type=int, default=0)
    pp.add_argument("--batch", type=int, default=256)
    pp.add_argument("--hidden", default="256,256")
    pp.add_argument("--out", required=True)
    pp.add_argument("--batches")
    pc = sub.add_parser("compare")
    pc.add_argument("dir")
    pc.add_argument("--agent", default="hiql", choices=sorted(PAIRS))
    ps = sub.add_parser("stats")
    ps.add_argument("files", nargs=2)
    a = p.parse_args()
    {"prepare": prepare, "compare": compare, "stats": stats}[a.command](a)


if __name__ == "__main__":
    main()
