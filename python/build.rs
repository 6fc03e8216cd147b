//! Links the extension with an rpath to the `mujoco` wheel's directory next to the installed
//! package (`site-packages/mujoco/libmujoco.so.3.17.0`), so `import waymark` needs no
//! LD_LIBRARY_PATH: MuJoCo comes from the PyPI wheel the package depends on.
fn main() {
    println!("cargo:rustc-cdylib-link-arg=-Wl,-rpath,$ORIGIN/../mujoco");
}
