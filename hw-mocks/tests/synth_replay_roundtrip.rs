//! Acceptance: synth → MCAP → replay source gives byte-identical payloads and
//! metadata. The renderer is run again independently of the file and every
//! replayed frame is compared with what it renders.

use std::time::Duration;

use stairsense_drivers::{FrameSource, PixelFormat, SourceError, StreamId};
use stairsense_hw_mocks::replay::{ReplayOptions, ReplaySource, ReplayTiming};
use stairsense_hw_mocks::synth::{self, PolEye, PolRenderer, Scene, SceneModel, SynthConfig, TofRenderer};

#[test]
fn replayed_frames_equal_the_renderer_output() {
    let cfg = SynthConfig {
        scene: Scene::Upstairs,
        frames: 3,
        seed: 21,
        right: true,
        pixel_format: PixelFormat::Mono12p,
        dense_every: 0,
        ..SynthConfig::default()
    };
    let dir = std::env::temp_dir().join(format!("stairsense-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("rt.mcap");
    synth::synthesize(&cfg, &path).unwrap();

    let model = SceneModel::build(&cfg).unwrap();
    let left = PolRenderer::new(&model, PolEye::Left).unwrap();
    let right = PolRenderer::new(&model, PolEye::Right).unwrap();
    let tof = TofRenderer::new(&model);
    let mut raw = vec![0u8; left.raw_len()];
    let n = (model.rig().tof.width * model.rig().tof.height) as usize;
    let (mut depth, mut ir) = (vec![0u16; n], vec![0u16; n]);

    let mut src =
        ReplaySource::open(&path, ReplayOptions { timing: ReplayTiming::Fast, ..ReplayOptions::default() }).unwrap();
    src.start().unwrap();
    let mut counts = [0u32; 4];
    loop {
        let f = match src.next_frame(Duration::from_secs(5)) {
            Ok(f) => f,
            Err(SourceError::EndOfStream { .. }) => break,
            Err(e) => panic!("{e}"),
        };
        let k = f.meta.seq as u32;
        counts[f.meta.stream.index()] += 1;
        let (expected_meta, expected): (_, Vec<u8>) = match f.meta.stream {
            StreamId::PolLeft | StreamId::PolRight => {
                let r = if f.meta.stream == StreamId::PolLeft { &left } else { &right };
                r.render(k, &mut raw, None, None).unwrap();
                (model.pol_meta(f.meta.stream, k), raw.clone())
            }
            StreamId::TofDepth | StreamId::TofIr => {
                tof.render(k, &mut depth, &mut ir, None).unwrap();
                let px = if f.meta.stream == StreamId::TofDepth { &depth } else { &ir };
                (model.tof_meta(f.meta.stream, k), px.iter().flat_map(|v| v.to_le_bytes()).collect())
            }
        };
        assert_eq!(f.meta, expected_meta, "{} frame {k}: metadata", f.meta.stream);
        assert!(f.data() == expected.as_slice(), "{} frame {k}: payload differs", f.meta.stream);
    }
    assert_eq!(counts[StreamId::PolLeft.index()], 3);
    assert_eq!(counts[StreamId::PolRight.index()], 3);
    assert!(counts[StreamId::TofDepth.index()] >= 1);
    assert_eq!(counts[StreamId::TofDepth.index()], counts[StreamId::TofIr.index()]);
}
