//! Integration tests of embedmatch-embed: one binary, one module per area.

mod clip_parity;
mod clip_weights;
mod effnet;
#[path = "../../../../tests/support/inputs.rs"]
mod inputs;
mod parity;
