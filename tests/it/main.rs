//! End-to-end tests of the two binaries and the tools: one binary, one module per
//! command (each runs `embedmatch` or `embedmatch-prep` as a user would).

#[path = "../support/field_common.rs"]
mod field_common;
#[path = "../support/inputs.rs"]
mod inputs;
#[path = "../support/online_common.rs"]
mod online_common;
#[path = "../support/prep_common.rs"]
mod prep_common;

mod align;
mod baselines_tool;
mod bench_synth;
mod calibrate_rule_tool;
mod cli;
mod clip_align;
mod embed;
mod eval_suite;
mod field;
mod field_corruption;
mod field_region;
mod flight_table_tool;
mod fuzz_replay;
mod hostile;
mod layers;
mod mavlink;
mod prep;
mod prep_shard;
mod projection;
mod simulation;
mod synth_frame;
mod synth_scene;
