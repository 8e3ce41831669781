//! One module per subcommand.

pub mod bench_synth;
pub mod embed;
