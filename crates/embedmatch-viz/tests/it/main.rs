//! Integration tests of embedmatch-viz: one binary, one module per area.

mod figures;
#[path = "../../../../tests/support/inputs.rs"]
mod inputs;
