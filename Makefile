# The two commands of the README: `make demo` and `make test`.
MUJOCO_LIB := third_party/mujoco/lib/libmujoco.so.3.17.0

.PHONY: setup demo test lint bench bench-torch
setup: $(MUJOCO_LIB)
	./scripts/setup-system.sh

$(MUJOCO_LIB): scripts/setup-mujoco.sh
	./scripts/setup-mujoco.sh

# The README's first command, about 15 minutes after the build on 2 cores: the scripted oracle
# on AntMaze-Medium (a rerun recording); GCBC, GCIVL and QPHIL trained on PointMaze-Medium
# navigate data and evaluated on its 50 Random pairs (2 seeds); GCIVL on AntMaze-Medium
# navigate data, evaluated on D4RL's task and the Random pairs (1 seed); one evaluation of each
# maze recorded; the tables printed, and all of it in out/report.html.
demo: setup
	cargo build --release --bin waymark
	mkdir -p out
	./target/release/waymark rollout antmaze-medium-v0 --policy oracle --episodes 20 --record out/demo.rrd
	./target/release/waymark bench --agents gcbc,gcivl,qphil --envs random-pointmaze-medium-v0@pointmaze-medium-navigate-v0 --seeds 0..2 --preset demo-point --out out/demo-point
	./target/release/waymark bench --agents gcivl --envs antmaze-medium-navigate-v0,random-antmaze-medium-v0@antmaze-medium-navigate-v0 --seeds 0 --preset demo-ant --out out/demo-ant
	./target/release/waymark eval out/demo-ant/runs/gcivl__antmaze-medium-navigate-v0__seed0 --record out/demo-eval.rrd
	./target/release/waymark eval out/demo-point/runs/qphil__pointmaze-medium-navigate-v0__seed0 --env random-pointmaze-medium-v0 --record out/demo-qphil.rrd
	./target/release/waymark report out/demo-point out/demo-ant --out out/report.html

# The suite, then the Python package from a real Python process (Gymnasium's checker,
# SyncVectorEnv, OGBench's loader), then each kind of recording in the real rerun viewer
# (screenshots under Xvfb), then the cluster path on a real one-node Slurm (slurmctld, slurmd,
# munged; started and stopped by the script), all with the binary the suite built.
test: setup
	cargo test --workspace
	./scripts/python-test.sh target/debug/waymark
	./scripts/viewer-test.sh target/debug/waymark
	./scripts/slurm-test.sh target/debug/waymark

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
