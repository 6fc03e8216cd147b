//! Gymnasium-style `check_env` over every registered environment id.

use waymark_envs::checker::check_env;
use waymark_registry::{Family, Registry};

#[test]
fn every_registered_env_passes_the_checker() {
    let registry = Registry::builtin();
    let ids = registry.ids();
    assert_eq!(ids.len(), 4 * Family::ALL.len(), "4 built-in mazes x every family: {ids:?}");
    for id in ids {
        let mut env = registry.make(&id).unwrap_or_else(|e| panic!("{id}: {e}"));
        check_env(&mut env, 3).unwrap_or_else(|e| panic!("{id}: {e}"));
    }
}
