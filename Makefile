# The two commands of the README: `make demo` and `make test`.
MUJOCO_LIB := third_party/mujoco/lib/libmujoco.so.3.17.0

.PHONY: setup demo test bench
setup: $(MUJOCO_LIB)
	./scripts/setup-hdf5.sh

$(MUJOCO_LIB): scripts/setup-mujoco.sh
	./scripts/setup-mujoco.sh

# Roll out the scripted oracle on AntMaze-Medium and write a rerun recording, then collect a
# small play dataset (or reuse the cached one) and show what it holds.
demo: setup
	cargo build --release --bin waymark
	mkdir -p out
	./target/release/waymark rollout antmaze-medium-v0 --policy oracle --episodes 20 --record out/demo.rrd
	./target/release/waymark collect antmaze-medium-play-v0 --episodes 50 --steps 1000 --out out/demo-play.npz
	./target/release/waymark dataset inspect out/demo-play.npz --record out/demo-play.rrd

test: setup
	cargo test --workspace

bench: setup
	cargo bench -p waymark-envs --bench env_speed
	cargo bench -p waymark-datasets --bench dataset_speed
