//! ESRI world files (.tfw/.pgw/.jgw/.wld): six numbers giving the affine transform
//! of an image, referenced to the centre of its top-left pixel.

use super::transform::GeoTransform;
use std::path::{Path, PathBuf};

/// Parses world-file text into a corner-referenced transform.
pub fn parse_world_file(text: &str) -> Result<GeoTransform, String> {
    let values: Vec<f64> = text
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| format!("{t:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    if values.len() != 6 {
        return Err(format!("expected 6 numbers, found {}", values.len()));
    }
    let [a, d, b, e, c, f] = [
        values[0], values[1], values[2], values[3], values[4], values[5],
    ];
    // (c, f) is the centre of pixel (0, 0), i.e. pixel coordinate (0.5, 0.5).
    let t = GeoTransform {
        coeffs: [c - 0.5 * a - 0.5 * b, a, b, f - 0.5 * d - 0.5 * e, d, e],
    };
    if t.is_valid() {
        Ok(t)
    } else {
        Err(format!("degenerate transform {values:?}"))
    }
}

/// The world files that may accompany `image`, in the order they are looked for:
/// `.pgw`-style (first and last letter of the extension + w), `.pngw`-style, `.wld`.
pub fn world_file_candidates(image: &Path) -> Vec<PathBuf> {
    let Some(ext) = image.extension().and_then(|e| e.to_str()) else {
        return vec![image.with_extension("wld")];
    };
    let mut names = Vec::new();
    let chars: Vec<char> = ext.chars().collect();
    if let (Some(first), Some(last)) = (chars.first(), chars.last()) {
        names.push(format!("{first}{last}w"));
    }
    names.push(format!("{ext}w"));
    names.push("wld".to_string());
    let mut out = Vec::new();
    for n in names {
        for v in [n.to_lowercase(), n.to_uppercase()] {
            let p = image.with_extension(&v);
            if !out.contains(&p) {
                out.push(p);
            }
        }
    }
    out
}

/// The first existing world file beside `image`.
pub fn find_world_file(image: &Path) -> Option<PathBuf> {
    world_file_candidates(image)
        .into_iter()
        .find(|p| p.is_file())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_file_refers_to_the_pixel_centre() {
        let t = parse_world_file("0.5\n0\n0\n-0.5\n1000.25\n2000.75\n").unwrap();
        let p = t.pixel_to_map(0.0, 0.0);
        assert_eq!((p.x, p.y), (1000.0, 2001.0));
        let c = t.pixel_to_map(0.5, 0.5);
        assert_eq!((c.x, c.y), (1000.25, 2000.75));
    }

    #[test]
    fn bad_world_files_are_rejected() {
        assert!(parse_world_file("1 0 0 -1 5").is_err());
        assert!(parse_world_file("1 0 0 -1 5 x").is_err());
        assert!(parse_world_file("0 0 0 0 5 5").is_err());
    }

    #[test]
    fn candidates_follow_the_esri_naming() {
        let c = world_file_candidates(Path::new("/a/tile.png"));
        assert_eq!(c[0], Path::new("/a/tile.pgw"));
        assert!(c.contains(&PathBuf::from("/a/tile.pngw")));
        assert!(c.contains(&PathBuf::from("/a/tile.wld")));
        let c = world_file_candidates(Path::new("x.tif"));
        assert_eq!(c[0], Path::new("x.tfw"));
        let c = world_file_candidates(Path::new("x.jpeg"));
        assert_eq!(c[0], Path::new("x.jgw"));
    }
}
