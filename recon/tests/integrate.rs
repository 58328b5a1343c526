//! Property tests of the integrators: exact gradient fields of known
//! surfaces integrate back; offsets; Neumann boundaries; cuts.

use proptest::prelude::*;
use stairsense_recon::integrate::dct::DctPoisson;
use stairsense_recon::integrate::fc::FrankotChellappa;
use stairsense_recon::integrate::screened::{ScreenedParams, ScreenedPoisson};
use stairsense_recon::integrate::{log_gradients_from_normals, GradientField};
use stairsense_recon::{Pinhole, Roi};

/// Edge gradients as exact differences of `l`, weight 1.
fn field_of(l: &[f32], w: usize, h: usize) -> GradientField {
    let mut g = GradientField::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if x + 1 < w {
                g.gx[i] = l[i + 1] - l[i];
                g.wx[i] = 1.0;
            }
            if y + 1 < h {
                g.gy[i] = l[i + w] - l[i];
                g.wy[i] = 1.0;
            }
            // Per-pixel central differences for FC.
            let xa = x.saturating_sub(1);
            let xb = (x + 1).min(w - 1);
            g.p[i] = (l[y * w + xb] - l[y * w + xa]) / (xb - xa) as f32;
            let ya = y.saturating_sub(1);
            let yb = (y + 1).min(h - 1);
            g.q[i] = (l[yb * w + x] - l[ya * w + x]) / (yb - ya) as f32;
        }
    }
    g
}

fn zero_mean(v: &mut [f32]) {
    let m = v.iter().map(|x| f64::from(*x)).sum::<f64>() / v.len() as f64;
    for x in v.iter_mut() {
        *x -= m as f32;
    }
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn surface(w: usize, h: usize, c: [f32; 6]) -> Vec<f32> {
    let mut l = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (x as f32 / w as f32, y as f32 / h as f32);
            l[y * w + x] = c[0] * u
                + c[1] * v
                + c[2] * u * v
                + c[3] * (3.0 * u).sin()
                + c[4] * (2.0 * v + 0.3).cos()
                + c[5] * u * u;
        }
    }
    l
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Consistent discretisation: exact differences integrate back to the
    /// surface (up to its mean), whatever the net rise (Neumann, not periodic).
    #[test]
    fn dct_recovers_known_surface(w in 8usize..70, h in 8usize..70, c in proptest::array::uniform6(-5.0f32..5.0)) {
        let mut truth = surface(w, h, c);
        let g = field_of(&truth, w, h);
        let mut dct = DctPoisson::new(w, h).unwrap();
        let mut out = vec![0.0; w * h];
        dct.integrate_into(&g, &mut out).unwrap();
        zero_mean(&mut truth);
        let scale = truth.iter().fold(0.0f32, |a, v| a.max(v.abs())).max(1.0);
        prop_assert!(max_diff(&out, &truth) < 2e-4 * scale, "max diff {}", max_diff(&out, &truth));
    }

    /// The output is zero-mean and ignores a constant offset of the surface;
    /// the screened solver takes the offset from the prior.
    #[test]
    fn offset_comes_from_the_prior(w in 8usize..48, h in 8usize..48, off in -100.0f32..100.0, c in proptest::array::uniform6(-3.0f32..3.0)) {
        let base = surface(w, h, c);
        let shifted: Vec<f32> = base.iter().map(|v| v + off).collect();
        let mut dct = DctPoisson::new(w, h).unwrap();
        let (mut a, mut b) = (vec![0.0; w * h], vec![0.0; w * h]);
        dct.integrate_into(&field_of(&base, w, h), &mut a).unwrap();
        dct.integrate_into(&field_of(&shifted, w, h), &mut b).unwrap();
        prop_assert!(max_diff(&a, &b) < 1e-4);
        let mean = a.iter().map(|v| f64::from(*v)).sum::<f64>() / a.len() as f64;
        prop_assert!(mean.abs() < 1e-4);
        let mut sp = ScreenedPoisson::new(w, h, ScreenedParams { max_iters: 30, rel_tol: 1e-7 }).unwrap();
        let lambda = vec![1e-3f32; w * h];
        let mut x = vec![0.0; w * h];
        sp.solve_into(&field_of(&shifted, w, h), &shifted, &lambda, &mut x).unwrap();
        prop_assert!(max_diff(&x, &shifted) < 2e-3 * (1.0 + off.abs()), "{}", max_diff(&x, &shifted));
    }
}

/// A pure ramp: Neumann DCT is exact; Frankot–Chellappa (periodic) is not.
#[test]
fn ramp_neumann_exact_fc_biased() {
    let (w, h) = (64, 48);
    let mut l: Vec<f32> = (0..w * h).map(|i| 0.5 * (i % w) as f32).collect();
    let g = field_of(&l, w, h);
    zero_mean(&mut l);
    let mut out = vec![0.0; w * h];
    DctPoisson::new(w, h).unwrap().integrate_into(&g, &mut out).unwrap();
    assert!(max_diff(&out, &l) < 1e-3, "dct {}", max_diff(&out, &l));
    FrankotChellappa::new(w, h).unwrap().integrate_into(&g, &mut out).unwrap();
    zero_mean(&mut out);
    assert!(max_diff(&out, &l) > 2.0, "fc {}", max_diff(&out, &l));
}

/// A step: unweighted DCT smears the jump; the screened solve with the
/// edges across the jump cut and a noisy prior keeps it.
#[test]
fn cut_keeps_a_step() {
    let (w, h) = (60, 40);
    let truth: Vec<f32> =
        (0..w * h).map(|i| if i % w < 30 { 0.01 * (i % w) as f32 } else { 1.0 + 0.01 * (i % w) as f32 }).collect();
    let mut g = field_of(&truth, w, h);
    // The polarization gradient across a jump is unknown (a normal says nothing about it): 0 there.
    for y in 0..h {
        g.gx[y * w + 29] = 0.01;
    }
    let mut dct_out = vec![0.0; w * h];
    DctPoisson::new(w, h).unwrap().integrate_into(&g, &mut dct_out).unwrap();
    let jump_dct = dct_out[w / 2 * w + 31] - dct_out[w / 2 * w + 28];
    assert!(jump_dct < 0.2, "dct smears the jump: {jump_dct}");
    for y in 0..h {
        g.wx[y * w + 29] = 0.0;
    }
    let prior: Vec<f32> =
        truth.iter().enumerate().map(|(i, v)| v + 0.02 * ((i * 7919 % 13) as f32 / 13.0 - 0.5)).collect();
    let lambda = vec![1e-3f32; w * h];
    let mut x = vec![0.0; w * h];
    let st =
        ScreenedPoisson::new(w, h, ScreenedParams::default()).unwrap().solve_into(&g, &prior, &lambda, &mut x).unwrap();
    assert_eq!(st.pieces, 2);
    assert!(max_diff(&x, &truth) < 0.01, "screened {}", max_diff(&x, &truth));
}

/// Perspective gradients of a tilted plane integrate to its metric depth.
#[test]
fn perspective_plane_is_metric() {
    let cam = Pinhole { width: 200, height: 160, fx: 300.0, fy: 310.0, cx: 97.0, cy: 83.0 };
    let roi = Roi { col0: 20, row0: 10, width: 150, height: 120 };
    // Plane n·P = c with n facing the camera.
    let n = {
        let v = [0.5f64, -0.3, -0.8];
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / l, v[1] / l, v[2] / l]
    };
    let c = -600.0;
    let mut z = vec![0.0f32; roi.len()];
    for y in 0..roi.height {
        for x in 0..roi.width {
            let r = cam.ray((roi.col0 + x) as f64, (roi.row0 + y) as f64);
            z[y * roi.width + x] = (c / (n[0] * r[0] + n[1] * r[1] + n[2] * r[2])) as f32;
        }
    }
    let normals = vec![[n[0] as f32, n[1] as f32, n[2] as f32]; roi.len()];
    let mut wt = vec![1.0f32; roi.len()];
    let mut g = GradientField::new(roi.width, roi.height);
    assert_eq!(log_gradients_from_normals(&cam, &roi, &normals, &mut wt, &mut g).unwrap(), 0);
    g.edges_from_pixels(&wt, None).unwrap();
    let mut l = vec![0.0; roi.len()];
    DctPoisson::new(roi.width, roi.height).unwrap().integrate_into(&g, &mut l).unwrap();
    // Scale from the true mean of ln z (what the prior provides).
    let m = z.iter().map(|v| f64::from(v.ln())).sum::<f64>() / z.len() as f64;
    let worst = l.iter().zip(&z).map(|(a, b)| ((f64::from(*a) + m).exp() as f32 - b).abs()).fold(0.0, f32::max);
    let zmax = z.iter().fold(0.0f32, |a, b| a.max(*b));
    assert!(worst < 1e-4 * zmax, "worst {worst} mm at depths up to {zmax}");
}

#[test]
fn bad_sizes_are_errors() {
    assert!(DctPoisson::new(1, 10).is_err());
    assert!(FrankotChellappa::new(10, 1).is_err());
    let mut d = DctPoisson::new(10, 10).unwrap();
    let g = GradientField::new(9, 10);
    let mut out = vec![0.0; 100];
    assert!(d.integrate_into(&g, &mut out).is_err());
    let mut short = vec![0.0; 99];
    assert!(d.solve_in_place(&mut short, 0.0).is_err());
    let mut sp = ScreenedPoisson::new(10, 10, ScreenedParams::default()).unwrap();
    let g = GradientField::new(10, 10);
    assert!(sp.solve_into(&g, &[0.0; 100], &[0.0; 99], &mut out).is_err());
}
