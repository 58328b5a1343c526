//! Normals, disambiguation and the whole chain on small synthetic inputs
//! made with the forward polarization model, plus bad-input handling.

use stairsense_recon::crease::RimDepth;
use stairsense_recon::disambig::{
    normals_from_depth_into, DisambigParams, Disambiguated, Disambiguator, RefField, SRC_NONE, SRC_POL_CREASE,
    SRC_POL_FILL, SRC_POL_STEREO, SRC_POL_TOF,
};
use stairsense_recon::integrate::screened::ScreenedParams;
use stairsense_recon::normals::{
    diffuse_dop, diffuse_dop_max, diffuse_zenith, NormalCandidates, NormalEstimator, NormalParams, FLAG_INVALID,
    FLAG_SPECULAR,
};
use stairsense_recon::surface::{
    Degraded, PolInput, ReconInput, ReconOutput, ReconParams, Reconstructor, Status, StereoInput,
};
use stairsense_recon::{Pinhole, ReconError, RigidTransform, Roi};

const CAM: Pinhole = Pinhole { width: 160, height: 120, fx: 200.0, fy: 200.0, cx: 79.5, cy: 59.5 };

fn unit(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

/// DoP and AoP of a diffuse surface with normal n seen through pixel (col, row), as the synth renders them.
fn forward(n: [f64; 3], col: f64, row: f64, ri: f64) -> (f32, f32) {
    let d = CAM.ray(col, row);
    let v = unit([-d[0], -d[1], -d[2]]);
    let c = (n[0] * v[0] + n[1] * v[1] + n[2] * v[2]).clamp(0.0, 1.0);
    let dop = diffuse_dop(c.acos(), ri);
    let (ex, ey) = (n[0] - c * v[0], n[1] - c * v[1]);
    let mut a = ey.atan2(ex);
    while a < 0.0 {
        a += std::f64::consts::PI;
    }
    while a >= std::f64::consts::PI {
        a -= std::f64::consts::PI;
    }
    (dop as f32, a as f32)
}

/// Full-image planes of a scene made of one plane per half (left/right), normals `nl`, `nr`.
fn planes(nl: [f64; 3], nr: [f64; 3]) -> (Vec<f32>, Vec<f32>, Vec<u8>) {
    let n = CAM.width * CAM.height;
    let (mut dop, mut aop) = (vec![0.0; n], vec![0.0; n]);
    for r in 0..CAM.height {
        for c in 0..CAM.width {
            let nn = if c < CAM.width / 2 { nl } else { nr };
            let (d, a) = forward(nn, c as f64, r as f64, 1.5);
            dop[r * CAM.width + c] = d;
            aop[r * CAM.width + c] = a;
        }
    }
    (dop, aop, vec![0; n])
}

fn dot(a: [f32; 3], b: [f64; 3]) -> f64 {
    f64::from(a[0]) * b[0] + f64::from(a[1]) * b[1] + f64::from(a[2]) * b[2]
}

#[test]
fn zenith_inverse_and_field_note_values() {
    for deg in [5.0f64, 20.0, 45.0, 70.0, 89.0] {
        let t = deg.to_radians();
        assert!((diffuse_zenith(diffuse_dop(t, 1.5), 1.5) - t).abs() < 1e-9);
    }
    assert!((diffuse_dop(60f64.to_radians(), 1.5) - 0.096).abs() < 2e-3);
    assert!((diffuse_dop_max(1.5) - 0.3846).abs() < 1e-3);
}

/// Off-axis pixels: one of the two candidates is the true normal (the zenith
/// is taken from the viewing ray); an optical-axis zenith would be off by the ray angle.
#[test]
fn candidates_contain_the_true_normal_off_axis() {
    let roi = Roi { col0: 0, row0: 0, width: 160, height: 120 };
    let n = unit([0.6, -0.2, -0.75]);
    let (dop, aop, mask) = planes(n, n);
    let p = NormalParams { pool_radius: 0, ..NormalParams::default() };
    let mut est = NormalEstimator::new(CAM, roi, p).unwrap();
    let mut out = NormalCandidates::new(160, 120);
    est.estimate_into(&dop, &aop, &mask, &mut out).unwrap();
    let mut worst = 0.0f64;
    for i in 0..roi.len() {
        let [a, b] = out.cand[i];
        let best = dot(a, n).max(dot(b, n));
        worst = worst.max(best.clamp(-1.0, 1.0).acos().to_degrees());
        assert_eq!(out.flags[i], 0);
    }
    assert!(worst < 0.05, "worst angle {worst}°");
}

#[test]
fn specular_and_invalid_pixels_are_flagged() {
    let roi = Roi { col0: 10, row0: 10, width: 20, height: 20 };
    let n = CAM.width * CAM.height;
    let mut dop = vec![0.1f32; n];
    let aop = vec![0.3f32; n];
    let mut mask = vec![0u8; n];
    dop[15 * CAM.width + 15] = 0.6;
    mask[20 * CAM.width + 20] = 1;
    let p = NormalParams { pool_radius: 0, ..NormalParams::default() };
    let mut est = NormalEstimator::new(CAM, roi, p).unwrap();
    let mut out = NormalCandidates::new(20, 20);
    est.estimate_into(&dop, &aop, &mask, &mut out).unwrap();
    assert_eq!(out.flags[5 * 20 + 5] & FLAG_SPECULAR, FLAG_SPECULAR);
    assert_eq!(out.weight[5 * 20 + 5], 0.0);
    assert_eq!(out.flags[10 * 20 + 10], FLAG_INVALID);
    assert_eq!(out.flags[0], 0);
    assert!(out.weight[0] > 0.99);
}

/// Both candidates of every pixel of the whole 160×120 image of `planes(nl, nr)` (no pooling).
fn whole_image_candidates(nl: [f64; 3], nr: [f64; 3]) -> NormalCandidates {
    let roi = Roi { col0: 0, row0: 0, width: 160, height: 120 };
    let (dop, aop, mask) = planes(nl, nr);
    let mut est = NormalEstimator::new(CAM, roi, NormalParams { pool_radius: 0, ..NormalParams::default() }).unwrap();
    let mut c = NormalCandidates::new(160, 120);
    est.estimate_into(&dop, &aop, &mask, &mut c).unwrap();
    c
}

/// Eq. 19 against `stereo` outside `holes`, eq. 20 against `tof` inside
/// (and the rims' planes with `rims`), every reference valid.
fn resolve_with_holes(
    d: &mut Disambiguator,
    c: &NormalCandidates,
    stereo: &[[f32; 3]],
    holes: &[u8],
    tof: &[[f32; 3]],
    rims: Option<RimDepth<'_>>,
    out: &mut Disambiguated,
) -> stairsense_recon::disambig::DisambigStats {
    let valid = vec![1u8; c.cand.len()];
    d.resolve_into(
        c,
        Some(RefField { normals: stereo, valid: &valid }),
        Some(holes),
        Some(RefField { normals: tof, valid: &valid }),
        rims,
        out,
    )
    .unwrap()
}

/// Eq. 19 with a noisy stereo reference picks the right candidate, and eq. 20
/// in the stereo holes picks it with the TOF reference even where the stereo reference is wrong.
#[test]
fn disambiguation_stereo_then_tof_in_holes() {
    let roi = Roi { col0: 0, row0: 0, width: 160, height: 120 };
    let (nl, nr) = (unit([0.6, 0.0, -0.8]), unit([-0.5, 0.3, -0.8]));
    let c = whole_image_candidates(nl, nr);
    let truth = |i: usize| if i % 160 < 80 { nl } else { nr };
    let n = roi.len();
    let mut state = 12345u64;
    let mut noise = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.4
    };
    // Stereo: noisy truth, but wrong (mirrored) in a block that is a hole.
    let mut stereo: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let t = truth(i);
            let v = unit([t[0] + noise(), t[1] + noise(), t[2]]);
            [v[0] as f32, v[1] as f32, v[2] as f32]
        })
        .collect();
    let mut holes = vec![0u8; n];
    for y in 40..80 {
        for x in 20..60 {
            let i = y * 160 + x;
            stereo[i] = [-stereo[i][0], -stereo[i][1], stereo[i][2]];
            holes[i] = 1;
        }
    }
    let tof: Vec<[f32; 3]> = (0..n).map(|i| truth(i).map(|v| v as f32)).collect();
    let valid = vec![1u8; n];
    let mut d = Disambiguator::new(160, 120, DisambigParams::default()).unwrap();
    let mut out = Disambiguated::new(160, 120);
    let st = resolve_with_holes(&mut d, &c, &stereo, &holes, &tof, None, &mut out);
    // Off the crease (where the per-region reference mixes both planes, ±radius px) all must be right.
    let off_crease = |i: usize| (i % 160).abs_diff(80) > 4;
    let wrong =
        (0..n).filter(|&i| off_crease(i) && c.weight[i] > 0.99 && dot(out.normals[i], truth(i)) < 0.999).count();
    assert_eq!(wrong, 0);
    // The hole's middle (20 px from its rim) is decided by the TOF; its rim
    // band takes the stereo-decided neighbours' choice (the same plane here).
    assert_eq!(out.source[60 * 160 + 40], SRC_POL_TOF);
    assert_eq!(out.source[60 * 160 + 22], SRC_POL_FILL);
    assert_eq!(out.source[10 * 160 + 10], SRC_POL_STEREO);
    assert_eq!(st.pol_tof + st.pol_fill, 40 * 40);
    assert!(st.pol_tof >= 16 * 16 && st.pol_fill > 0, "{st:?}");
    // Without the hole mask the mirrored stereo block flips its pixels.
    d.resolve_into(&c, Some(RefField { normals: &stereo, valid: &valid }), None, None, None, &mut out).unwrap();
    let inner = |i: usize| (44..76).contains(&(i / 160)) && (24..56).contains(&(i % 160)) && c.weight[i] > 0.99;
    let total = (0..n).filter(|&i| inner(i)).count();
    let wrong = (0..n).filter(|&i| inner(i) && dot(out.normals[i], truth(i)) < 0.999).count();
    assert!(total > 200 && wrong == total, "wrong {wrong} of {total}");
    // No reference at all: nothing chosen.
    d.resolve_into(&c, None, None, None, None, &mut out).unwrap();
    assert!(out.source.iter().all(|s| *s == SRC_NONE));
    assert!(out.weight.iter().all(|w| *w == 0.0));
}

/// A crease inside a narrow stereo hole (the stereo fails along it): the TOF
/// reference's crease is 6 px off (coarse, bent by multipath), so eq. 20
/// alone moves it; the stereo-decided rims put it back where it is.
#[test]
fn narrow_holes_take_the_stereo_rims_choice() {
    let roi = Roi { col0: 0, row0: 0, width: 160, height: 120 };
    // A V: both halves have the same candidate pair (azimuths π apart).
    let (nl, nr) = (unit([0.7, 0.0, -0.714]), unit([-0.7, 0.0, -0.714]));
    let c = whole_image_candidates(nl, nr);
    let n = roi.len();
    let truth = |x: usize| if x < 80 { nl } else { nr };
    let stereo: Vec<[f32; 3]> = (0..n).map(|i| truth(i % 160).map(|v| v as f32)).collect();
    // The stereo's hole: ±8 px around the crease, every row.
    let holes: Vec<u8> = (0..n).map(|i| u8::from((i % 160).abs_diff(80) <= 8)).collect();
    let tof: Vec<[f32; 3]> = (0..n).map(|i| truth((i % 160).saturating_sub(6)).map(|v| v as f32)).collect();
    let run = |fill: usize| {
        let p = DisambigParams { hole_fill_px: fill, ..DisambigParams::default() };
        let mut d = Disambiguator::new(160, 120, p).unwrap();
        let mut out = Disambiguated::new(160, 120);
        let st = resolve_with_holes(&mut d, &c, &stereo, &holes, &tof, None, &mut out);
        let wrong = (0..n).filter(|&i| c.weight[i] > 0.99 && dot(out.normals[i], truth(i % 160)) < 0.999).count();
        (wrong, st)
    };
    let (wrong_tof, st) = run(0);
    assert_eq!(st.pol_fill, 0);
    assert!(wrong_tof >= 120 * 5, "TOF alone: {wrong_tof} wrong");
    let (wrong_fill, st) = run(12);
    println!("wrong: TOF alone {wrong_tof}, with the fill {wrong_fill} ({st:?})");
    assert!(st.pol_fill > 120 * 15, "{st:?}");
    // Only the column on each side of the crease can tie (equally far from both rims).
    assert!(wrong_fill <= 120, "with the fill: {wrong_fill} wrong");
}

/// A crease inside a wide stereo hole that lies uneven about it (from 20 px
/// left of the crease to 40 px right): the fill reaches only 12 px in from
/// each rim and the TOF's crease is 6 px off, so the TOF moves it; the rims'
/// planes, anchored on the stereo depth, put it back where it is.
#[test]
fn creases_in_wide_holes_are_placed_by_the_rims_planes() {
    let roi = Roi { col0: 0, row0: 0, width: 160, height: 120 };
    let (nl, nr) = (unit([0.7, 0.0, -0.714]), unit([-0.7, 0.0, -0.714]));
    let c = whole_image_candidates(nl, nr);
    let n = roi.len();
    let truth = |x: usize| if x < 80 { nl } else { nr };
    // A valley 500 mm away: the crease's ray is column 80, each face's plane
    // through the crease point; the visible face is the nearer plane.
    let crease = CAM.ray(80.0, 59.5).map(|v| v * 500.0);
    let plane = |m: [f64; 3], col: f64, row: f64| {
        let r = CAM.ray(col, row);
        (m[0] * crease[0] + m[1] * crease[1] + m[2] * crease[2]) / (m[0] * r[0] + m[1] * r[1] + m[2] * r[2])
    };
    let depth: Vec<f32> = (0..n)
        .map(|i| {
            let (col, row) = ((i % 160) as f64, (i / 160) as f64);
            plane(nl, col, row).min(plane(nr, col, row)) as f32
        })
        .collect();
    assert!(depth[60 * 160 + 80] > depth[60 * 160 + 40] && depth[60 * 160 + 80] > depth[60 * 160 + 120]);
    let stereo: Vec<[f32; 3]> = (0..n).map(|i| truth(i % 160).map(|v| v as f32)).collect();
    let holes: Vec<u8> = (0..n).map(|i| u8::from((60..=120).contains(&(i % 160)))).collect();
    let tof: Vec<[f32; 3]> = (0..n).map(|i| truth((i % 160).saturating_sub(6)).map(|v| v as f32)).collect();
    let run = |crease_px: usize| {
        let p = DisambigParams { crease_px, ..DisambigParams::default() };
        let mut d = Disambiguator::new(160, 120, p).unwrap();
        let mut out = Disambiguated::new(160, 120);
        // The stereo depth here is exact: a small σ (0.02 px of disparity).
        let rims = RimDepth { depth_mm: &depth, sigma_per_mm: 0.02 / (200.0 * 50.0), cam: CAM, roi };
        let st = resolve_with_holes(&mut d, &c, &stereo, &holes, &tof, Some(rims), &mut out);
        // Rows 20–99: farther out this wide-angle test camera (fx 200) turns a
        // face's mirrored candidate more than `fill_max_deg` off the other face,
        // and the rims' planes stand aside there (the TOF decides).
        let wrong = (0..n)
            .filter(|&i| (20..100).contains(&(i / 160)))
            .filter(|&i| c.weight[i] > 0.99 && dot(out.normals[i], truth(i % 160)) < 0.999)
            .count();
        (wrong, st, out)
    };
    let (wrong_tof, st, _) = run(0);
    assert_eq!(st.pol_crease, 0);
    assert!(wrong_tof >= 80 * 5, "without the rims' planes: {wrong_tof} wrong");
    let (wrong, st, out) = run(64);
    println!("wrong: without the rims' planes {wrong_tof}, with them {wrong} ({st:?})");
    assert!(st.pol_crease > 80 * 30, "{st:?}");
    assert_eq!(out.source[60 * 160 + 82], SRC_POL_CREASE);
    // Only the crease's own column can tie (both planes meet on its ray).
    assert!(wrong <= 80, "with the rims' planes: {wrong} wrong");
    // The counts still add up to the hole's pixels.
    assert_eq!(st.pol_tof + st.pol_fill + st.pol_crease, 120 * 61, "{st:?}");
}

/// Where both references exist, eq. 19's reference is their blend with
/// weights 1 : (z/z₀)²: a stereo reference pointing at the wrong candidate
/// decides near by (its weight 0.9 at 0.5 m), but a TOF reference pointing
/// at the right one wins far away (0.06 at 6 m); stereo alone (z₀ = 0)
/// keeps the wrong choice there.
#[test]
fn far_pixels_lean_on_the_tof_reference() {
    let roi = Roi { col0: 0, row0: 0, width: 160, height: 120 };
    let nl = unit([0.6, 0.0, -0.8]);
    let c = whole_image_candidates(nl, nl);
    let n = roi.len();
    let truth = nl.map(|v| v as f32);
    let d3 = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    // Each pixel's farther candidate (the mirrored azimuth).
    let wrong: Vec<[f32; 3]> =
        c.cand.iter().map(|k| if d3(k[0], truth) < d3(k[1], truth) { k[0] } else { k[1] }).collect();
    let right = vec![truth; n];
    let holes = vec![0u8; n];
    let run = |z_mm: f32, z0_mm: f32| {
        let depth = vec![z_mm; n];
        let p = DisambigParams { ref_equal_depth_mm: z0_mm, ..DisambigParams::default() };
        let mut d = Disambiguator::new(160, 120, p).unwrap();
        let mut out = Disambiguated::new(160, 120);
        let rims = RimDepth { depth_mm: &depth, sigma_per_mm: 1e-6, cam: CAM, roi };
        resolve_with_holes(&mut d, &c, &wrong, &holes, &right, Some(rims), &mut out);
        (0..n).filter(|&i| c.weight[i] > 0.99).filter(|&i| d3(out.normals[i], truth) > 0.99).count()
    };
    let confident = (0..n).filter(|&i| c.weight[i] > 0.99).count();
    assert!(confident > n / 2, "{confident}");
    assert_eq!(run(500.0, 1500.0), 0, "near: the stereo reference decides");
    assert_eq!(run(6000.0, 0.0), 0, "stereo alone");
    let far = run(6000.0, 1500.0);
    assert_eq!(far, confident, "far: the TOF reference decides");
}

/// Small islands where the stereo reference points nearer the wrong
/// candidate (its noise is correlated over the matching window) are turned
/// back by the mean choice around them; the V's crease, where that mean is
/// a blend of both faces, stays where the reference put it.
#[test]
fn flipped_islands_are_turned_back_and_the_crease_stays() {
    let (nl, nr) = (unit([0.7, 0.0, -0.714]), unit([-0.7, 0.0, -0.714]));
    let c = whole_image_candidates(nl, nr);
    let n = 160 * 120;
    let truth = |i: usize| if i % 160 < 80 { nl } else { nr };
    // The reference is right except in three 5×5 islands, where it is the other face's normal.
    let island = |i: usize| {
        let (x, y) = (i % 160, i / 160);
        [(30, 30), (120, 90), (60, 100)].iter().any(|&(cx, cy)| x.abs_diff(cx) <= 2 && y.abs_diff(cy) <= 2)
    };
    let stereo: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let t = if island(i) {
                if i % 160 < 80 {
                    nr
                } else {
                    nl
                }
            } else {
                truth(i)
            };
            t.map(|v| v as f32)
        })
        .collect();
    let valid = vec![1u8; n];
    let run = |p: DisambigParams| {
        let mut d = Disambiguator::new(160, 120, p).unwrap();
        let mut out = Disambiguated::new(160, 120);
        let st =
            d.resolve_into(&c, Some(RefField { normals: &stereo, valid: &valid }), None, None, None, &mut out).unwrap();
        let wrong: Vec<usize> = (0..n).filter(|&i| dot(out.normals[i], truth(i)) < 0.999).collect();
        (wrong, st)
    };
    let (wrong, st) = run(DisambigParams { island_deg: 0.0, ..DisambigParams::default() });
    assert_eq!(st.island, 0);
    assert!(wrong.iter().filter(|&&i| island(i)).count() >= 3 * 9, "islands' cores flip without the cleanup");
    let (wrong, st) = run(DisambigParams::default());
    // Only the crease's own columns can tie (the reference averaged across it).
    assert!(wrong.iter().all(|&i| (i % 160).abs_diff(80) <= 1), "wrong at {:?}", &wrong[..wrong.len().min(8)]);
    assert!(st.island >= 3 * 9 && st.island <= 3 * 25, "{st:?}");
}

/// The Canny hole region covers the invalid stereo pixels and the rims of a depth jump.
#[test]
fn stereo_holes_from_canny() {
    let (w, h) = (80, 60);
    let mut depth = vec![1000.0f32; w * h];
    let mut valid = vec![1u8; w * h];
    for y in 0..h {
        for x in 50..w {
            depth[y * w + x] = 1300.0;
        }
    }
    for y in 10..20 {
        for x in 10..20 {
            valid[y * w + x] = 0;
        }
    }
    let mut d = Disambiguator::new(w, h, DisambigParams { hole_dilate_px: 2, ..DisambigParams::default() }).unwrap();
    let holes = d.stereo_holes_into(&depth, &valid).unwrap().to_vec();
    assert_eq!(holes[15 * w + 15], 1);
    assert_eq!(holes[15 * w + 21], 1, "dilated");
    assert_eq!(holes[30 * w + 50], 1, "depth-jump rim");
    assert_eq!(holes[30 * w + 30], 0);
    assert_eq!(holes[30 * w + 70], 0);
}

#[test]
fn normals_from_depth_of_a_plane() {
    let roi = Roi { col0: 0, row0: 0, width: 160, height: 120 };
    let n = unit([0.3, -0.4, -0.8]);
    let mut depth = vec![0.0f32; roi.len()];
    for y in 0..120 {
        for x in 0..160 {
            let r = CAM.ray(x as f64, y as f64);
            depth[y * 160 + x] = (-500.0 / (n[0] * r[0] + n[1] * r[1] + n[2] * r[2])) as f32;
        }
    }
    let valid = vec![1u8; roi.len()];
    let mut out = vec![[0.0f32; 3]; roi.len()];
    let mut ov = vec![0u8; roi.len()];
    normals_from_depth_into(&CAM, &roi, &depth, &valid, 2, 0.05, &mut out, &mut ov).unwrap();
    assert!(ov.iter().all(|v| *v == 1));
    assert!(out.iter().all(|o| dot(*o, n) > 0.99999));
}

fn plane_points(n: [f64; 3], c: f64) -> Vec<[f32; 3]> {
    // A TOF-like grid of points on the plane n·P = c, seen from the pol camera (identity transform).
    let mut pts = Vec::new();
    for v in 0..60 {
        for u in 0..80 {
            // Two points per cell side, centred in the 4-px cells (a cell's mean
            // sits at its centre; with a fixed off-centre phase the prior has a slope-times-offset bias).
            let r = CAM.ray(u as f64 * 2.0 + 0.5, v as f64 * 2.0 + 0.5);
            let z = c / (n[0] * r[0] + n[1] * r[1] + n[2] * r[2]);
            pts.push([(r[0] * z) as f32, (r[1] * z) as f32, z as f32]);
        }
    }
    pts
}

/// The true depth over `roi` of the plane n·P = c.
fn plane_depth(roi: &Roi, n: [f64; 3], c: f64) -> Vec<f32> {
    let mut depth = vec![0.0f32; roi.len()];
    for y in 0..roi.height {
        for x in 0..roi.width {
            let r = CAM.ray((roi.col0 + x) as f64, (roi.row0 + y) as f64);
            depth[y * roi.width + x] = (c / (n[0] * r[0] + n[1] * r[1] + n[2] * r[2])) as f32;
        }
    }
    depth
}

/// The chain on a V-like pair of planes with exact inputs: metric depth,
/// every status, and typed errors for bad sizes.
#[test]
fn chain_statuses_and_accuracy() {
    let roi = Roi { col0: 20, row0: 10, width: 120, height: 100 };
    let n = unit([0.5, 0.0, -0.85]);
    let (dop, aop, mask) = planes(n, n);
    let pts = plane_points(n, -500.0);
    let depth = plane_depth(&roi, n, -500.0);
    let mut rec = Reconstructor::new(CAM, roi, RigidTransform::IDENTITY, ReconParams::default()).unwrap();
    // Stereo covers the solve window (the ROI and its margin); the output is the ROI.
    let win = rec.window();
    assert!(win.width > roi.width && win.height > roi.height);
    let win_depth = plane_depth(&win, n, -500.0);
    let valid = vec![1u8; win.len()];
    let mut out = ReconOutput::new(&roi);
    let pol = PolInput { dop: &dop, aop: &aop, mask: &mask };
    let stereo = StereoInput { depth_mm: &win_depth, valid: &valid, normals: None };
    let full = ReconInput { pol, tof_points_mm: Some(&pts), stereo: Some(stereo), right_camera: true, tof_age_ms: 0.0 };
    assert_eq!(rec.reconstruct_into(&full, &mut out).unwrap(), Status::Ok);
    let errs: Vec<f32> = out.depth_mm.iter().zip(&depth).map(|(a, b)| (a - b).abs()).collect();
    let (wi, worst) = errs.iter().enumerate().fold((0, 0.0f32), |a, (i, e)| if *e > a.1 { (i, *e) } else { a });
    let mean = errs.iter().sum::<f32>() / errs.len() as f32;
    assert!(
        worst < 0.2 && mean < 0.02,
        "worst {worst} mm at {} {}, mean {mean}, {:?}",
        wi % roi.width,
        wi / roi.width,
        out.stats
    );
    let tof_only = ReconInput { stereo: None, right_camera: false, ..full };
    assert_eq!(rec.reconstruct_into(&tof_only, &mut out).unwrap(), Status::Degraded(Degraded::NoRightCamera));
    let worst = out.depth_mm.iter().zip(&depth).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1.0, "TOF only worst {worst} mm");
    let no_stereo = ReconInput { stereo: None, right_camera: true, ..full };
    assert_eq!(rec.reconstruct_into(&no_stereo, &mut out).unwrap(), Status::Degraded(Degraded::NoStereo));
    let zero = vec![0.0f32; dop.len()];
    let low = ReconInput { pol: PolInput { dop: &zero, aop: &aop, mask: &mask }, ..full };
    assert_eq!(rec.reconstruct_into(&low, &mut out).unwrap(), Status::Degraded(Degraded::LowDop));
    let none = ReconInput { tof_points_mm: None, stereo: None, ..full };
    assert_eq!(rec.reconstruct_into(&none, &mut out).unwrap(), Status::Degraded(Degraded::NoReference));
    assert!(out.valid.iter().all(|v| *v == 0));
    // NaN everywhere: no panic, a status.
    let nan = vec![f32::NAN; dop.len()];
    let nan_pts = vec![[f32::NAN; 3]; 10];
    let bad = ReconInput { pol: PolInput { dop: &nan, aop: &nan, mask: &mask }, tof_points_mm: Some(&nan_pts), ..full };
    assert!(rec.reconstruct_into(&bad, &mut out).is_ok());
    // Bad sizes.
    let short = vec![0.0f32; 5];
    let e =
        rec.reconstruct_into(&ReconInput { pol: PolInput { dop: &short, aop: &aop, mask: &mask }, ..full }, &mut out);
    assert!(matches!(e, Err(ReconError::Size { name: "dop", .. })), "{e:?}");
    let e = rec.reconstruct_into(
        &ReconInput { stereo: Some(StereoInput { depth_mm: &short, valid: &valid, normals: None }), ..full },
        &mut out,
    );
    assert!(matches!(e, Err(ReconError::Size { .. })));
    // Stereo on the ROI alone, not on the window: a size error naming it.
    let roi_valid = vec![1u8; roi.len()];
    let e = rec.reconstruct_into(
        &ReconInput { stereo: Some(StereoInput { depth_mm: &depth, valid: &roi_valid, normals: None }), ..full },
        &mut out,
    );
    assert!(matches!(e, Err(ReconError::Size { name: "stereo.depth_mm", .. })), "{e:?}");
    let mut small = ReconOutput::new(&Roi { col0: 0, row0: 0, width: 10, height: 10 });
    assert!(matches!(rec.reconstruct_into(&full, &mut small), Err(ReconError::Size { .. })));
}

#[test]
fn bad_construction_is_an_error() {
    let p = ReconParams::default();
    let t = RigidTransform::IDENTITY;
    let outside = Roi { col0: 100, row0: 0, width: 100, height: 50 };
    assert!(matches!(Reconstructor::new(CAM, outside, t, p), Err(ReconError::RoiOutside { .. })));
    let tiny = Roi { col0: 0, row0: 0, width: 4, height: 50 };
    assert!(matches!(Reconstructor::new(CAM, tiny, t, p), Err(ReconError::RoiTooSmall { .. })));
    let ok = Roi { col0: 0, row0: 0, width: 50, height: 50 };
    let bad_n = ReconParams { normals: NormalParams { refractive_index: 0.9, ..NormalParams::default() }, ..p };
    assert!(matches!(Reconstructor::new(CAM, ok, t, bad_n), Err(ReconError::Parameter { .. })));
    let bad_cam = Pinhole { fx: f64::NAN, ..CAM };
    assert!(Reconstructor::new(bad_cam, ok, t, p).is_err());
    let bad_s = ReconParams { grad_sigma: 0.0, ..p };
    assert!(Reconstructor::new(CAM, ok, t, bad_s).is_err());
    for v in [90.0, -1.0, f32::NAN] {
        let bad_z = ReconParams { grad_zenith_ref_deg: v, ..p };
        assert!(
            matches!(
                Reconstructor::new(CAM, ok, t, bad_z),
                Err(ReconError::Parameter { name: "grad_zenith_ref_deg", .. })
            ),
            "{v}"
        );
    }
}

/// The frontal gradient σ (`gradnoise`): on a plane seen at 26–38° from the
/// rays the surface leans more on a bumped stereo prior with it than
/// without; on one seen at 54–66° (above the 45° reference) nothing changes,
/// to the bit.
#[test]
fn frontal_normals_lean_on_the_prior_and_grazing_ones_do_not() {
    let roi = Roi { col0: 60, row0: 40, width: 40, height: 40 };
    let run = |tilt_deg: f64, zref: f32| {
        let t = tilt_deg.to_radians();
        let n = unit([t.sin(), 0.0, -t.cos()]);
        let (dop, aop, mask) = planes(n, n);
        let pts = plane_points(n, -500.0);
        let truth = plane_depth(&roi, n, -500.0);
        // A 1 mm bump in the stereo depth at the ROI's centre.
        let bumped: Vec<f32> = truth
            .iter()
            .enumerate()
            .map(|(i, z)| {
                let (dx, dy) = ((i % roi.width) as f32 - 19.5, (i / roi.width) as f32 - 19.5);
                z + (-(dx * dx + dy * dy) / 72.0).exp()
            })
            .collect();
        let valid = vec![1u8; roi.len()];
        // A heavier prior than the pipeline's (its screening length, ~8 px,
        // then matches the bump), solved to convergence.
        let screened = ScreenedParams { max_iters: 200, rel_tol: 1e-9 };
        // No margin: the bump sits in the window's middle either way.
        let p = ReconParams {
            grad_zenith_ref_deg: zref,
            grad_sigma: 2e-3,
            screened,
            margin_px: 0,
            ..ReconParams::default()
        };
        let mut rec = Reconstructor::new(CAM, roi, RigidTransform::IDENTITY, p).unwrap();
        let mut out = ReconOutput::new(&roi);
        let input = ReconInput {
            pol: PolInput { dop: &dop, aop: &aop, mask: &mask },
            tof_points_mm: Some(&pts),
            stereo: Some(StereoInput { depth_mm: &bumped, valid: &valid, normals: None }),
            right_camera: true,
            tof_age_ms: 0.0,
        };
        assert_eq!(rec.reconstruct_into(&input, &mut out).unwrap(), Status::Ok);
        // The bump's share in the shape: the centre's error above the mean error.
        let mean = out.depth_mm.iter().zip(&truth).map(|(a, b)| a - b).sum::<f32>() / roi.len() as f32;
        let c = 20 * roi.width + 20;
        (out.depth_mm[c] - truth[c] - mean, out.depth_mm.clone())
    };
    let (plain, _) = run(32.0, 0.0);
    let (frontal, _) = run(32.0, 45.0);
    assert!(
        plain > 0.05 && frontal > 1.2 * plain,
        "bump followed {plain} mm with one σ, {frontal} mm with the frontal σ"
    );
    let (_, a) = run(60.0, 0.0);
    let (_, b) = run(60.0, 45.0);
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
}

/// The window follows the detector: moved, it reconstructs exactly as a
/// reconstructor built there; a move outside the image is an error that
/// leaves it where it was.
#[test]
fn a_moved_window_reconstructs_as_one_built_there() {
    let (home, there) =
        (Roi { col0: 0, row0: 0, width: 100, height: 80 }, Roi { col0: 40, row0: 30, width: 100, height: 80 });
    let n = unit([0.4, -0.3, -0.85]);
    let (dop, aop, mask) = planes(n, n);
    let pts = plane_points(n, -500.0);
    let p = ReconParams::default();
    let mut built = Reconstructor::new(CAM, there, RigidTransform::IDENTITY, p).unwrap();
    let mut moved = Reconstructor::new(CAM, home, RigidTransform::IDENTITY, p).unwrap();
    // Both windows have one size; near the image's bottom the window is
    // shifted up to stay inside, the ROI off its centre.
    assert_eq!(moved.window_at(there.col0, there.row0), built.window());
    let win = built.window();
    // 100×80 grown by 16 is 132×112, then 135×120 (FFT-friendly), and 120 is the whole image's height.
    assert_eq!((win.col0, win.row0, win.width, win.height), (23, 0, 135, 120));
    let depth = plane_depth(&win, n, -500.0);
    let valid = vec![1u8; win.len()];
    let input = ReconInput {
        pol: PolInput { dop: &dop, aop: &aop, mask: &mask },
        tof_points_mm: Some(&pts),
        stereo: Some(StereoInput { depth_mm: &depth, valid: &valid, normals: None }),
        right_camera: true,
        tof_age_ms: 0.0,
    };
    let (mut a, mut b) = (ReconOutput::new(&there), ReconOutput::new(&there));
    // A frame at home first, so that nothing of it may linger.
    moved.reconstruct_into(&input, &mut b).unwrap();
    moved.move_to(there.col0, there.row0).unwrap();
    assert_eq!(moved.roi(), there);
    assert_eq!(built.reconstruct_into(&input, &mut a).unwrap(), Status::Ok);
    assert_eq!(moved.reconstruct_into(&input, &mut b).unwrap(), Status::Ok);
    assert_eq!(a.valid, b.valid);
    let same = a.depth_mm.iter().zip(&b.depth_mm).all(|(x, y)| x.to_bits() == y.to_bits());
    assert!(same, "moved and built reconstructions differ");
    let e = moved.move_to(CAM.width - 50, 0);
    assert!(matches!(e, Err(ReconError::RoiOutside { .. })), "{e:?}");
    assert_eq!(moved.roi(), there);
    assert_eq!(moved.window(), win);
}

/// One-sided differences where a neighbour is missing, out of the window or
/// across a depth jump; no normal where both neighbours along an axis are.
#[test]
fn normals_from_depth_one_sided_at_holes_jumps_and_borders() {
    let (w, h) = (160usize, 120usize);
    let roi = Roi { col0: 0, row0: 0, width: w, height: h };
    let n = unit([0.3, -0.4, -0.8]);
    // Two parallel planes: c = 500 left of column 80, 600 from it (a 20 % jump).
    let mut depth = vec![0.0f32; roi.len()];
    for y in 0..h {
        for x in 0..w {
            let r = CAM.ray(x as f64, y as f64);
            let c = if x < 80 { 500.0 } else { 600.0 };
            depth[y * w + x] = (-c / (n[0] * r[0] + n[1] * r[1] + n[2] * r[2])) as f32;
        }
    }
    let mut valid = vec![1u8; roi.len()];
    // Row 40: column 32 missing (pixel 30 loses its right neighbour, 34 its left);
    // columns 48 and 52 missing (pixel 50 has neither horizontal neighbour).
    for x in [32, 48, 52] {
        valid[40 * w + x] = 0;
    }
    // A non-finite depth counts as missing too (pixel (60, 70) loses its lower neighbour).
    depth[72 * w + 60] = f32::NAN;
    let mut out = vec![[0.0f32; 3]; roi.len()];
    let mut ov = vec![0u8; roi.len()];
    normals_from_depth_into(&CAM, &roi, &depth, &valid, 2, 0.05, &mut out, &mut ov).unwrap();
    let at = |x: usize, y: usize| (ov[y * w + x], dot(out[y * w + x], n));
    for (x, y, why) in [
        (30, 40, "right neighbour missing"),
        (34, 40, "left neighbour missing"),
        (60, 70, "lower neighbour not finite"),
        (78, 60, "right neighbour across the jump"),
        (81, 60, "left neighbour across the jump"),
        (0, 0, "corner"),
        (w - 1, h - 1, "opposite corner"),
        (1, 90, "left border"),
    ] {
        let (v, d) = at(x, y);
        assert_eq!(v, 1, "({x}, {y}): {why}");
        assert!(d > 0.99999, "({x}, {y}) {why}: n·truth {d}");
    }
    assert_eq!(at(50, 40).0, 0, "both horizontal neighbours missing");
    assert_eq!(at(32, 40).0, 0, "a missing pixel has no normal");
    assert_eq!(out[40 * w + 50], [0.0, 0.0, -1.0]);
}

/// Out-of-range disambiguation settings are refused with their name, not a
/// panic (the transforms square their radius).
#[test]
fn bad_reach_and_margin_settings_are_refused() {
    for (p, name) in [
        (DisambigParams { crease_px: usize::MAX, ..DisambigParams::default() }, "crease_px"),
        (DisambigParams { hole_fill_px: 1 << 40, ..DisambigParams::default() }, "hole_fill_px"),
        (DisambigParams { crease_sigmas: f32::NAN, ..DisambigParams::default() }, "crease_sigmas"),
        (DisambigParams { crease_sigmas: -1.0, ..DisambigParams::default() }, "crease_sigmas"),
        (DisambigParams { ref_equal_depth_mm: -1.0, ..DisambigParams::default() }, "ref_equal_depth_mm"),
        (DisambigParams { ref_equal_depth_mm: f32::INFINITY, ..DisambigParams::default() }, "ref_equal_depth_mm"),
    ] {
        match Disambiguator::new(160, 120, p) {
            Err(stairsense_recon::ReconError::Parameter { name: got, .. }) => assert_eq!(got, name),
            other => panic!("{name}: {other:?}"),
        }
    }
    assert!(Disambiguator::new(160, 120, DisambigParams { crease_px: 4096, ..DisambigParams::default() }).is_ok());
}
