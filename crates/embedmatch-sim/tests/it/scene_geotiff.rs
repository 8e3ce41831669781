//! Scenes written as GeoTIFF: georeferencing tags, tiling, pixels equal to
//! in-memory windows, determinism per seed, and atomic output.

use embedmatch_core::geo::writer::TILE_PX;
use embedmatch_core::geom::Point;
use embedmatch_sim::scene::{Domain, Scene, SceneError, SceneSpec, EPSG_UTM_34N};
use std::fs::File;
use tiff::decoder::{Decoder, DecodingResult};
use tiff::tags::Tag;

fn small_spec(seed: u64) -> SceneSpec {
    SceneSpec {
        top_left: Point::new(431_000.0, 5_552_000.0),
        ..SceneSpec::square(150.0, 0.5, seed)
    }
}

fn decode(path: &std::path::Path) -> (Decoder<File>, Vec<u8>) {
    let mut dec = Decoder::new(File::open(path).unwrap()).unwrap();
    let pixels = match dec.read_image().unwrap() {
        DecodingResult::U8(v) => v,
        other => panic!(
            "expected 8-bit samples, got {:?}",
            std::mem::discriminant(&other)
        ),
    };
    (dec, pixels)
}

#[test]
fn geotiff_has_projected_georeferencing_and_the_rendered_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::generate(small_spec(7)).unwrap();
    let path = dir.path().join("summer.tif");
    let mut last = 0;
    scene
        .write_geotiff(
            Domain::Summer,
            &path,
            &mut |done, total| {
                assert!(done > last && done <= total);
                last = done;
            },
            None,
        )
        .unwrap();
    assert_eq!(last, 300);
    let (mut dec, pixels) = decode(&path);
    assert_eq!(dec.dimensions().unwrap(), (300, 300));
    assert_eq!(dec.chunk_dimensions(), (TILE_PX, TILE_PX));
    assert_eq!(dec.get_tag_u32(Tag::Compression).unwrap(), 8, "DEFLATE");
    assert_eq!(
        dec.get_tag_f64_vec(Tag::ModelPixelScaleTag).unwrap(),
        vec![0.5, 0.5, 0.0]
    );
    assert_eq!(
        dec.get_tag_f64_vec(Tag::ModelTiepointTag).unwrap(),
        vec![0.0, 0.0, 0.0, 431_000.0, 5_552_000.0, 0.0]
    );
    let keys = dec.get_tag_u16_vec(Tag::GeoKeyDirectoryTag).unwrap();
    let key = |id: u16| keys[4..].chunks(4).find(|k| k[0] == id).map(|k| k[3]);
    assert_eq!(
        keys[3] as usize * 4 + 4,
        keys.len(),
        "key count matches the directory"
    );
    assert_eq!(key(1024), Some(1), "GTModelType = projected");
    assert_eq!(key(1025), Some(1), "GTRasterType = PixelIsArea");
    assert_eq!(key(3072), Some(EPSG_UTM_34N), "ProjectedCSType");

    // The file holds exactly what an in-memory window of the same ground shows.
    let window = scene
        .render_window(
            Domain::Summer,
            Point::new(431_000.0, 5_552_000.0),
            0.5,
            300,
            300,
        )
        .unwrap();
    assert_eq!(pixels, window.into_raw());
    assert!(!dir.path().join("summer.tif.partial").exists());
}

#[test]
fn same_seed_same_bytes_other_seed_other_scene() {
    let dir = tempfile::tempdir().unwrap();
    let write = |seed: u64, name: &str| {
        let p = dir.path().join(name);
        Scene::generate(small_spec(seed))
            .unwrap()
            .write_geotiff(Domain::Autumn, &p, &mut |_, _| {}, None)
            .unwrap();
        std::fs::read(p).unwrap()
    };
    let a = write(3, "a.tif");
    let b = write(3, "b.tif");
    let c = write(4, "c.tif");
    assert_eq!(a, b, "same seed must give identical files");
    assert_ne!(a, c);
}

#[test]
fn windows_agree_wherever_they_are_cut() {
    // A pixel is a function of its ground position only: two overlapping windows
    // (rendered in different bands and thread splits) agree on their overlap.
    let scene = Scene::generate(small_spec(9)).unwrap();
    let tl = Point::new(431_020.0, 5_551_980.0);
    let a = scene
        .render_window(Domain::Autumn, tl, 0.5, 120, 90)
        .unwrap();
    let b = scene
        .render_window(Domain::Autumn, tl + Point::new(10.0, -5.0), 0.5, 60, 40)
        .unwrap();
    for (x, y, p) in b.enumerate_pixels() {
        assert_eq!(p, a.get_pixel(x + 20, y + 10), "pixel ({x}, {y})");
    }
}

#[test]
fn invalid_specs_are_refused() {
    for spec in [
        SceneSpec::square(0.0, 0.25, 1),
        SceneSpec::square(-10.0, 0.25, 1),
        SceneSpec::square(100.0, 0.0, 1),
        SceneSpec::square(100.0, f64::NAN, 1),
        SceneSpec::square(0.1, 0.25, 1),
        SceneSpec::square(1e9, 0.25, 1),
    ] {
        assert!(
            matches!(
                Scene::generate(spec.clone()),
                Err(SceneError::InvalidSpec(_))
            ),
            "{spec:?}"
        );
    }
}

#[test]
fn the_project_geotiff_reader_reads_scene_files() {
    use embedmatch_core::geo::{OpenOptions, PixelWindow, Raster};
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::generate(small_spec(5)).unwrap();
    let path = dir.path().join("autumn.tif");
    scene
        .write_geotiff(Domain::Autumn, &path, &mut |_, _| {}, None)
        .unwrap();
    let raster = Raster::open(&path, &OpenOptions::default()).unwrap();
    assert_eq!((raster.width(), raster.height()), (300, 300));
    assert_eq!(raster.crs().epsg(), u32::from(EPSG_UTM_34N));
    let p = raster.transform().pixel_to_map(0.0, 0.0);
    assert_eq!((p.x, p.y), (431_000.0, 5_552_000.0));
    let q = raster.transform().pixel_to_map(2.0, 1.0);
    assert_eq!(
        (q.x, q.y),
        (431_001.0, 5_551_999.5),
        "north-up, 0.5 m pixels"
    );
    // A window across a tile boundary holds the rendered pixels.
    let win = raster
        .read_window(PixelWindow::new(240, 250, 40, 20))
        .unwrap();
    let want = scene
        .render_window(
            Domain::Autumn,
            Point::new(431_120.0, 5_551_875.0),
            0.5,
            40,
            20,
        )
        .unwrap();
    assert_eq!(win.rgb, want);
    assert!(win.valid.pixels().all(|v| v[0] != 0));
}
