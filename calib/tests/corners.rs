//! The corner detector on analytically rendered boards (pixel-integrated by
//! supersampling, perspective, noise): every corner labelled right and
//! sub-pixel accurate, partial views labelled or rejected as ambiguous,
//! and no board in plain noise.

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use stairsense_calib::corners::CornerError;
use stairsense_calib::{detect_board, BoardSpec, CornerConfig, ImageView};

const BOARD: BoardSpec = BoardSpec { inner_cols: 12, inner_rows: 9, square_mm: 10.0 };

/// A homography board(mm) → pixel: a tilted board seen by a pinhole camera.
fn camera_homography(f: f64, c: [f64; 2], rx: f64, ry: f64, t: [f64; 3]) -> Matrix3<f64> {
    let r = nalgebra::Rotation3::from_euler_angles(rx, ry, 0.1);
    let k = Matrix3::new(f, 0.0, c[0], 0.0, f, c[1], 0.0, 0.0, 1.0);
    let m = r.matrix();
    let h =
        Matrix3::from_columns(&[m.column(0).into_owned(), m.column(1).into_owned(), Vector3::new(t[0], t[1], t[2])]);
    k * h
}

/// Board albedo at board coordinates (origin at inner corner (0, 0)): 13 × 10
/// squares, square (0, 0) before inner corner (0, 0) dark, 10 mm light margin.
fn albedo(x: f64, y: f64) -> f32 {
    let (sq, nx, ny) = (10.0, 13.0, 10.0);
    let (u, v) = (x / sq + 1.0, y / sq + 1.0);
    if u < -1.0 || v < -1.0 || u > nx + 1.0 || v > ny + 1.0 {
        return 0.25;
    }
    if u < 0.0 || v < 0.0 || u >= nx || v >= ny {
        return 0.85;
    }
    if (u.floor() as i64 + v.floor() as i64) % 2 == 0 {
        0.06
    } else {
        0.85
    }
}

fn render(w: usize, h: usize, hm: &Matrix3<f64>, noise: f32, seed: u64) -> Vec<f32> {
    let inv = hm.try_inverse().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = 4;
    let mut img = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for sy in 0..n {
                for sx in 0..n {
                    let px = x as f64 - 0.5 + (sx as f64 + 0.5) / n as f64;
                    let py = y as f64 - 0.5 + (sy as f64 + 0.5) / n as f64;
                    let b = inv * Vector3::new(px, py, 1.0);
                    acc += albedo(b.x / b.z, b.y / b.z);
                }
            }
            let z: f32 = rng.sample(StandardNormal);
            img[y * w + x] = 200.0 * acc / (n * n) as f32 + noise * z;
        }
    }
    img
}

fn truth(hm: &Matrix3<f64>, i: usize, j: usize) -> [f64; 2] {
    let p = hm * Vector3::new(i as f64 * 10.0, j as f64 * 10.0, 1.0);
    [p.x / p.z, p.y / p.z]
}

#[test]
fn a_tilted_board_is_found_whole_and_sub_pixel() {
    let (w, h) = (640, 480);
    let hm = camera_homography(456.0, [320.0, 240.0], 0.5, -0.3, [-50.0, -40.0, 450.0]);
    let img = render(w, h, &hm, 2.0, 11);
    let d = detect_board(&ImageView { width: w, height: h, data: &img }, &BOARD, &CornerConfig::default()).unwrap();
    assert!(d.complete, "{} corners", d.corners.len());
    let mut sq = 0.0;
    for c in &d.corners {
        let t = truth(&hm, c.i, c.j);
        let e = (c.px[0] - t[0]).hypot(c.px[1] - t[1]);
        assert!(e < 0.3, "corner ({}, {}) off by {e} px", c.i, c.j);
        sq += e * e;
    }
    let rms = (sq / d.corners.len() as f64).sqrt();
    // 1 % noise on 10 px squares, one frame (measured 0.114 px; OpenCV is of the same order).
    assert!(rms < 0.15, "rms {rms} px");
}

/// Like `render`, but each pixel integrates a 1.5 px box (pixel area and
/// optics, as the synth renders the TOF), without noise.
fn render_blurred(w: usize, h: usize, hm: &Matrix3<f64>) -> Vec<f32> {
    let inv = hm.try_inverse().unwrap();
    let n = 6;
    let mut img = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for sy in 0..n {
                for sx in 0..n {
                    let px = x as f64 + 1.5 * ((sx as f64 + 0.5) / n as f64 - 0.5);
                    let py = y as f64 + 1.5 * ((sy as f64 + 0.5) / n as f64 - 0.5);
                    let b = inv * Vector3::new(px, py, 1.0);
                    acc += albedo(b.x / b.z, b.y / b.z);
                }
            }
            img[y * w + x] = 200.0 * acc / (n * n) as f32;
        }
    }
    img
}

/// Squares of about 7 px with their edges 20–30° off the pixel grid (the TOF's
/// view of the board): gradient-based refinement locks towards the pixel grid
/// here (measured: 0.082 px rms with the Förstner step alone, 0.014 px with
/// the junction model fit).
#[test]
fn small_squares_off_the_pixel_grid_are_not_pixel_locked() {
    let (w, h) = (640, 480);
    let hm = camera_homography(456.0, [320.0, 240.0], 0.25, -0.2, [-50.0, -40.0, 650.0]);
    let hm = Matrix3::new(0.906, -0.423, 0.0, 0.423, 0.906, 0.0, 0.0, 0.0, 1.0) * hm;
    let c = hm * Vector3::new(60.0, 40.0, 1.0);
    let shift = Matrix3::new(1.0, 0.0, 320.0 - c.x / c.z, 0.0, 1.0, 240.0 - c.y / c.z, 0.0, 0.0, 1.0);
    let hm = shift * hm;
    let img = render_blurred(w, h, &hm);
    let d = detect_board(&ImageView { width: w, height: h, data: &img }, &BOARD, &CornerConfig::default()).unwrap();
    assert!(d.complete, "{} corners", d.corners.len());
    let sq: f64 = d
        .corners
        .iter()
        .map(|c| {
            let t = truth(&hm, c.i, c.j);
            (c.px[0] - t[0]).powi(2) + (c.px[1] - t[1]).powi(2)
        })
        .sum();
    let rms = (sq / d.corners.len() as f64).sqrt();
    let spacing = {
        let (a, b) = (truth(&hm, 5, 4), truth(&hm, 6, 4));
        (a[0] - b[0]).hypot(a[1] - b[1])
    };
    eprintln!("spacing {spacing:.2} px, rms {rms:.4} px");
    assert!(spacing < 9.0, "squares of {spacing} px");
    assert!(rms < 0.04, "rms {rms} px");
}

#[test]
fn a_partial_view_is_labelled_right_or_rejected() {
    let (w, h) = (640, 480);
    // Off the left edge: the board's right end and both long edges stay in view.
    let hm = camera_homography(900.0, [320.0, 240.0], 0.2, 0.3, [-200.0, -40.0, 450.0]);
    let img = render(w, h, &hm, 2.0, 12);
    match detect_board(&ImageView { width: w, height: h, data: &img }, &BOARD, &CornerConfig::default()) {
        Ok(d) => {
            assert!(!d.complete);
            for c in &d.corners {
                let t = truth(&hm, c.i, c.j);
                let e = (c.px[0] - t[0]).hypot(c.px[1] - t[1]);
                assert!(e < 0.3, "corner ({}, {}) off by {e} px: mislabelled", c.i, c.j);
            }
        }
        Err(CornerError::Ambiguous { .. }) => {}
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn noise_has_no_board() {
    let (w, h) = (320, 240);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let img: Vec<f32> = (0..w * h).map(|_| 100.0 + 10.0 * rng.sample::<f32, _>(StandardNormal)).collect();
    let r = detect_board(&ImageView { width: w, height: h, data: &img }, &BOARD, &CornerConfig::default());
    assert!(r.is_err());
    let bad = detect_board(&ImageView { width: 10, height: 10, data: &img[..50] }, &BOARD, &CornerConfig::default());
    assert!(matches!(bad, Err(CornerError::BadImage { .. })));
}
