use stairsense::recon_eval::{eval_params, frame_roi, render_frame, run, stereo_standin, Inputs, StereoStandIn};
use stairsense_hw_mocks::synth::Scene;
#[test]
#[ignore]
fn diag() {
    let seeds: Vec<u64> =
        std::env::var("DSEEDS").unwrap_or("0 1 2".into()).split_whitespace().map(|s| s.parse().unwrap()).collect();
    for seed in seeds {
        let f = render_frame(Scene::Vplate, seed, None, 0).unwrap();
        if f.v_angle_deg != Some(90.0) {
            println!("seed {seed} angle {:?}", f.v_angle_deg);
        }
        let roi = frame_roi(&f, 600, 500);
        let st = stereo_standin(&f, &roi, &StereoStandIn::default(), seed);
        let (out, _, status) = run(&f, roi, eval_params(), Inputs { stereo: true, tof: true }, &st).unwrap();
        let iw = f.cam.width as usize;
        let mut bins = [0usize; 6]; // border<5, border<15, stereo hole, near hole(<10), apex(|nx| small?), other
        let mut worst = vec![];
        for y in 0..roi.height {
            for x in 0..roi.width {
                let gi = (roi.row0 + y) * iw + roi.col0 + x;
                let zt = f.truth_depth_mm[gi];
                if !zt.is_finite() || f.truth_normals[gi][0].abs() <= 0.2 {
                    continue;
                }
                let e = (out.depth_mm[y * roi.width + x] - zt).abs();
                if e > 0.8 {
                    let bd = x.min(y).min(roi.width - 1 - x).min(roi.height - 1 - y);
                    let i = y * roi.width + x;
                    let k = if bd < 5 {
                        0
                    } else if bd < 15 {
                        1
                    } else if st.1[i] == 0 {
                        2
                    } else {
                        5
                    };
                    bins[k] += 1;
                    worst.push((e, x, y, st.1[i]));
                }
            }
        }
        worst.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap());
        println!(
            "seed {seed} {status:?}: >0.8mm px: border<5 {} border<15 {} in-hole {} other {}; worst {:?}",
            bins[0],
            bins[1],
            bins[2],
            bins[5],
            &worst[..worst.len().min(8)]
        );
        // hole-adjacent breakdown for "other"
    }
}
