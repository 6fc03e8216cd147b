# The two commands of the README: `make demo` and `make test`.
MUJOCO_LIB := third_party/mujoco/lib/libmujoco.so.3.17.0

.PHONY: setup demo test lint bench bench-torch
setup: $(MUJOCO_LIB)
	./scripts/setup-system.sh

$(MUJOCO_LIB): scripts/setup-mujoco.sh
	./scripts/setup-mujoco.sh

# Roll out the scripted oracle on AntMaze-Medium (a rerun recording), then the learning
# pipeline on the `demo` preset: collect a small diverse dataset (cached), train GCBC and QPHIL
# on two seeds each, evaluate, print the success table, and record one run of each.
demo: setup
	cargo build --release --bin waymark
	mkdir -p out
	./target/release/waymark rollout antmaze-medium-v0 --policy oracle --episodes 20 --record out/demo.rrd
	./target/release/waymark bench --agents gcbc,qphil --envs antmaze-medium-diverse-v0 --seeds 0..2 --preset demo --out out/demo-bench
	./target/release/waymark eval out/demo-bench/runs/gcbc__antmaze-medium-diverse-v0__seed0 --record out/demo-eval.rrd
	./target/release/waymark eval out/demo-bench/runs/qphil__antmaze-medium-diverse-v0__seed0 --record out/demo-qphil.rrd

test: setup
	cargo test --workspace

# The gate CI runs before the tests: formatting and every clippy warning as an error.
lint: setup
	cargo fmt --all --check
	cargo clippy --workspace --all-targets -- -D warnings

bench: setup
	cargo bench -p waymark-envs --bench env_speed
	cargo bench -p waymark-datasets --bench dataset_speed
	cargo bench -p waymark-learn --bench learning_speed
	cargo bench -p waymark-learn --bench agent_speed

# The training step against PyTorch on CPU, side by side (installs torch into a venv once).
bench-torch: setup
	./scripts/bench-vs-torch.sh
