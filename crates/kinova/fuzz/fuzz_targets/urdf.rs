//! Fuzz target: arbitrary text as a URDF, loaded as the Gen3's chain (base to end effector)
//! and, when it loads, its forward kinematics and Jacobian at the zero configuration. Nothing
//! may panic, hang or abort.
#![no_main]

use geotask_kinova::{Chain, ChainSpec};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(chain) = Chain::from_urdf_str(text, &ChainSpec::gen3()) {
        let q = vec![0.0; chain.dof()];
        let _ = chain.base_from_effector(&q);
        let _ = chain.check_within_limits(&q);
        let _ = chain.jacobian(&q);
    }
});
