//! Records which optional test inputs are present (see tests/support/probe_inputs.rs).

include!("tests/support/probe_inputs.rs");

fn main() {
    probe_inputs(&[
        Input::EffnetWeights,
        Input::Wildnav,
        Input::Python3,
        Input::OpenCv,
        Input::Pymavlink,
        Input::Slurm,
        Input::Peers,
    ]);
}
