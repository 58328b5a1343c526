//! Speed of the chain on a 600×500 ROI of the 1224×1024 angle image:
//! `cargo bench -p stairsense-recon --bench integrate`.
//! Inputs: an analytic 90° V-plate at 0.5 m with the forward polarization
//! model plus noise, TOF-like points, a stereo-like depth map.

use criterion::{criterion_group, criterion_main, Criterion};
use stairsense_recon::integrate::dct::DctPoisson;
use stairsense_recon::integrate::fc::FrankotChellappa;
use stairsense_recon::integrate::screened::{ScreenedParams, ScreenedPoisson};
use stairsense_recon::integrate::GradientField;
use stairsense_recon::normals::diffuse_dop;
use stairsense_recon::surface::{
    PolInput, ReconInput, ReconOutput, ReconParams, Reconstructor, StageTimes, StereoInput,
};
use stairsense_recon::{Pinhole, RigidTransform, Roi};

const CAM: Pinhole = Pinhole { width: 1224, height: 1024, fx: 1846.3, fy: 1847.0, cx: 604.0, cy: 519.0 };
const ROI: Roi = Roi { col0: 304, row0: 269, width: 600, height: 500 };

fn vplate_normal(x: f64) -> [f64; 3] {
    let s = std::f64::consts::FRAC_1_SQRT_2;
    if x < 0.0 {
        [s, 0.0, -s]
    } else {
        [-s, 0.0, -s]
    }
}

/// Depth of the V (apex 500 mm on the axis) along ray (rx, ry, 1).
fn vplate_z(rx: f64) -> f64 {
    // Plane through the apex (0, 0, 500) with normal n: n·P = n·apex.
    let n = vplate_normal(rx);
    let c = n[2] * 500.0;
    c / (n[0] * rx + n[2])
}

struct Lcg(u64);
impl Lcg {
    fn u(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn n(&mut self) -> f64 {
        (-2.0 * self.u().max(1e-12).ln()).sqrt() * (std::f64::consts::TAU * self.u()).cos()
    }
}

/// DoP, AoP, mask (full image), TOF points, stereo depth and validity (ROI).
type Inputs = (Vec<f32>, Vec<f32>, Vec<u8>, Vec<[f32; 3]>, Vec<f32>, Vec<u8>);

fn inputs() -> Inputs {
    let mut g = Lcg(7);
    let n = CAM.width * CAM.height;
    let (mut dop, mut aop) = (vec![0.0f32; n], vec![0.0f32; n]);
    for r in 0..CAM.height {
        for c in 0..CAM.width {
            let d = CAM.ray(c as f64, r as f64);
            let nn = vplate_normal(d[0]);
            let l = (d[0] * d[0] + d[1] * d[1] + 1.0).sqrt();
            let v = [-d[0] / l, -d[1] / l, -1.0 / l];
            let cz = nn[0] * v[0] + nn[1] * v[1] + nn[2] * v[2];
            let rho = diffuse_dop(cz.acos(), 1.5) + 0.01 * g.n();
            let (ex, ey) = (nn[0] - cz * v[0], nn[1] - cz * v[1]);
            let a = (ey.atan2(ex) + 0.05 * g.n()).rem_euclid(std::f64::consts::PI);
            dop[r * CAM.width + c] = rho.max(0.0) as f32;
            aop[r * CAM.width + c] = a as f32;
        }
    }
    let mut pts = Vec::with_capacity(640 * 480);
    for v in 0..480 {
        for u in 0..640 {
            let rx = (u as f64 - 320.0) / 456.0;
            let ry = (v as f64 - 240.0) / 457.0;
            let z = vplate_z(rx) + 2.0 * g.n();
            pts.push([(rx * z) as f32, (ry * z) as f32, z as f32]);
        }
    }
    let mut sd = vec![0.0f32; ROI.len()];
    let mut sv = vec![1u8; ROI.len()];
    for y in 0..ROI.height {
        for x in 0..ROI.width {
            let d = CAM.ray((ROI.col0 + x) as f64, (ROI.row0 + y) as f64);
            sd[y * ROI.width + x] = (vplate_z(d[0]) + 0.5 * g.n()) as f32;
            if (x as i64 - 100).pow(2) + (y as i64 - 100).pow(2) < 900 {
                sv[y * ROI.width + x] = 0;
            }
        }
    }
    (dop, aop, vec![0u8; n], pts, sd, sv)
}

fn bench(c: &mut Criterion) {
    let (dop, aop, mask, pts, sd, sv) = inputs();
    let mut rec = Reconstructor::new(CAM, ROI, RigidTransform::IDENTITY, ReconParams::default()).unwrap();
    let mut out = ReconOutput::new(&ROI);
    let input = ReconInput {
        pol: PolInput { dop: &dop, aop: &aop, mask: &mask },
        tof_points_mm: Some(&pts),
        stereo: Some(StereoInput { depth_mm: &sd, valid: &sv, normals: None }),
        right_camera: true,
        tof_age_ms: 0.0,
    };
    // Per-stage times (µs, median of 30 frames), printed before criterion's figures.
    for (name, inp) in [("stereo+tof", input), ("tof only", ReconInput { stereo: None, right_camera: false, ..input })]
    {
        let t: Vec<_> = (0..30)
            .map(|_| {
                rec.reconstruct_into(&inp, &mut out).unwrap();
                out.stats.times
            })
            .collect();
        println!("stages {name}: {} ({:?})", StageTimes::median_line(&t), out.stats.solve);
    }
    c.bench_function("reconstruct_600x500_stereo_tof", |b| b.iter(|| rec.reconstruct_into(&input, &mut out).unwrap()));
    let tof_only = ReconInput { stereo: None, right_camera: false, ..input };
    c.bench_function("reconstruct_600x500_tof_only", |b| b.iter(|| rec.reconstruct_into(&tof_only, &mut out).unwrap()));

    let (w, h) = (ROI.width, ROI.height);
    let mut gf = GradientField::new(w, h);
    for i in 0..w * h {
        gf.gx[i] = 1e-3 * ((i % 97) as f32 / 97.0 - 0.5);
        gf.gy[i] = 1e-3 * ((i % 89) as f32 / 89.0 - 0.5);
        gf.p[i] = gf.gx[i];
        gf.q[i] = gf.gy[i];
        gf.wx[i] = 1.0;
        gf.wy[i] = 1.0;
    }
    let mut x = vec![0.0f32; w * h];
    let mut dct = DctPoisson::new(w, h).unwrap();
    c.bench_function("dct_poisson_600x500", |b| b.iter(|| dct.integrate_into(&gf, &mut x).unwrap()));
    let mut sp = ScreenedPoisson::new(w, h, ScreenedParams::default()).unwrap();
    let prior = vec![0.0f32; w * h];
    let lambda = vec![1e-3f32; w * h];
    c.bench_function("screened_poisson_600x500", |b| b.iter(|| sp.solve_into(&gf, &prior, &lambda, &mut x).unwrap()));
    let mut fc = FrankotChellappa::new(w, h).unwrap();
    c.bench_function("frankot_chellappa_600x500", |b| b.iter(|| fc.integrate_into(&gf, &mut x).unwrap()));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
