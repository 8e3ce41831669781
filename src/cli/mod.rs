//! One module per subcommand.

pub mod align;
pub mod bench_synth;
pub mod inspect;
pub mod model;
pub mod synth_field;
pub mod synth_scene;
