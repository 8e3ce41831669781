//! Library enums taken by name on the command line.
//!
//! The libraries do not depend on clap, so their enums cannot derive
//! `clap::ValueEnum`; each names its values instead, and [`parser`] turns that
//! list into a clap value parser with the same help, possible values and errors a
//! derived one gives.

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use embedmatch_core::align::Method;
use embedmatch_embed::registry::EmbedderKind;
use embedmatch_online::mavlink::CameraMount;
use embedmatch_sim::flight::PathShape;

/// An enum whose values the command line names.
pub trait Choice: Copy + Send + Sync + 'static {
    /// Every value, in the order help lists them.
    fn all() -> &'static [Self];
    fn name(self) -> &'static str;
    /// One line for `--help`.
    fn help(self) -> Option<&'static str> {
        None
    }
    /// Values that work but are not listed (test-only settings).
    fn hidden(self) -> bool {
        false
    }
}

/// A value parser for `T` by name: `#[arg(long, value_parser = parser::<T>())]`.
pub fn parser<T: Choice>() -> impl TypedValueParser<Value = T> {
    let values = T::all().iter().map(|&v| {
        let mut p = PossibleValue::new(v.name()).hide(v.hidden());
        if let Some(help) = v.help() {
            p = p.help(help);
        }
        p
    });
    PossibleValuesParser::new(values).try_map(|name: String| {
        T::all()
            .iter()
            .copied()
            .find(|v| v.name() == name)
            .ok_or_else(|| format!("unknown value {name:?}"))
    })
}

impl Choice for Method {
    fn all() -> &'static [Self] {
        &Method::ALL
    }
    fn name(self) -> &'static str {
        Method::name(self)
    }
}

impl Choice for PathShape {
    fn all() -> &'static [Self] {
        &PathShape::ALL
    }
    fn name(self) -> &'static str {
        PathShape::name(self)
    }
    fn help(self) -> Option<&'static str> {
        Some(match self {
            PathShape::Lawnmower => {
                "East–west survey lines joined at the ends, flown back when the area is used up"
            }
            PathShape::Smooth => {
                "A smooth random walk that turns back towards the centre near the edges"
            }
        })
    }
}

impl Choice for EmbedderKind {
    fn all() -> &'static [Self] {
        &EmbedderKind::ALL
    }
    fn name(self) -> &'static str {
        EmbedderKind::name(self)
    }
    fn help(self) -> Option<&'static str> {
        Some(match self {
            EmbedderKind::EffnetLite0 => {
                "Dense EfficientNet-Lite0: one forward pass per band, pooled per window"
            }
            EmbedderKind::ClipVitB32 => {
                "CLIP ViT-B/32 (the paper's model): each window cropped and embedded"
            }
            EmbedderKind::TestColour => {
                "Colour and gradient statistics: for testing prep itself, not for alignment"
            }
        })
    }
    fn hidden(self) -> bool {
        self == EmbedderKind::TestColour
    }
}

impl Choice for CameraMount {
    fn all() -> &'static [Self] {
        &[CameraMount::Body, CameraMount::Gimbal]
    }
    fn name(self) -> &'static str {
        match self {
            CameraMount::Body => "body",
            CameraMount::Gimbal => "gimbal",
        }
    }
    fn help(self) -> Option<&'static str> {
        Some(match self {
            CameraMount::Body => {
                "fixed to the body, image top to the nose: yaw, pitch and roll are the camera's"
            }
            CameraMount::Gimbal => "on a gimbal holding nadir: only the yaw is the camera's",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Probe {
        #[arg(long, value_parser = parser::<Method>(), default_value = "search")]
        method: Method,
    }

    #[test]
    fn names_parse_to_their_values_and_others_are_refused() {
        let p = Probe::try_parse_from(["probe", "--method", "adam"]).unwrap();
        assert_eq!(p.method, Method::Adam);
        assert_eq!(
            Probe::try_parse_from(["probe"]).unwrap().method,
            Method::Search
        );
        let e = Probe::try_parse_from(["probe", "--method", "sgd"])
            .err()
            .unwrap();
        let text = e.to_string();
        assert!(text.contains("invalid value 'sgd'"), "{text}");
        assert!(text.contains("paper, adam, search, global"), "{text}");
    }
}
