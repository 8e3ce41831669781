//! One module per subcommand.

pub mod align;
pub mod bench_synth;
pub mod embed;
pub mod eval;
pub mod eval_suite;
pub mod figures;
pub mod fly;
pub mod inspect;
pub mod model;
pub mod prep;
pub mod sim;
pub mod synth_field;
pub mod synth_frame;
pub mod synth_scene;
