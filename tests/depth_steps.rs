//! Tread levels on the committed synthetic TOF frames (noise, flying pixels,
//! multipath, dropouts): the depth building blocks end to end — cloud,
//! normals, up, level histogram. These dumps (seed 7) are where the
//! defaults were tuned; issue 6's accuracy figures must come from fresh seeds.

use std::path::PathBuf;

use stairsense::depth::{estimate_up, Cloud, CloudBuilder, CloudOptions, Level, LevelFinder, LevelOptions};
use stairsense::depth::{NormalEstimator, NormalOptions};
use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::StreamId;

/// Levels of every TOF frame of `name`, and the scene's true risers.
fn levels(name: &str) -> (Vec<Vec<Level>>, Vec<f64>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("hw-mocks/dumps/{name}.mcap"));
    let reader = DumpReader::open(&path).unwrap();
    let rig = reader.info().rig.clone().unwrap();
    let risers = reader
        .info()
        .scene
        .as_ref()
        .unwrap()
        .stairs
        .as_ref()
        .map_or(vec![], |s| s.steps.iter().map(|st| st.riser_mm).collect());
    let (w, h) = (rig.tof.width as usize, rig.tof.height as usize);
    let builder = CloudBuilder::new(&rig.tof, &rig.pol_from_tof);
    let mut cloud = Cloud::new(w, h);
    let mut normals = vec![[0.0; 3]; w * h];
    let mut est = NormalEstimator::new(w, h);
    let mut finder = LevelFinder::new(5.0);
    let mut out = Vec::new();
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec.unwrap() {
            if meta.stream != StreamId::TofDepth {
                continue;
            }
            let depth: Vec<u16> = data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
            builder.build(&depth, &CloudOptions::default(), None, &mut cloud).unwrap();
            est.compute(&cloud, &NormalOptions::default(), &mut normals);
            let up = estimate_up(&normals, [0.0, -1.0, 0.0]);
            let mut lv = Vec::new();
            finder.find(&cloud, &normals, up.up, &LevelOptions::default(), &mut lv);
            out.push(lv);
        }
    }
    (out, risers)
}

/// The level with the most points: the floor the wearer stands on.
fn floor_index(lv: &[Level]) -> usize {
    lv.iter().enumerate().max_by_key(|(_, l)| l.points).map_or(0, |(i, _)| i)
}

#[test]
fn upstairs_risers_from_tread_levels_are_within_5_mm() {
    let (frames, risers) = levels("upstairs");
    assert_eq!(frames.len(), 2);
    for (k, lv) in frames.iter().enumerate() {
        assert_eq!(floor_index(lv), 0, "frame {k}: the floor is the lowest level: {lv:?}");
        assert!(lv.len() >= 5, "frame {k}: {} levels: {lv:?}", lv.len());
        let errs: Vec<f64> =
            lv.windows(2).zip(&risers).map(|(p, truth)| (p[1].height_mm - p[0].height_mm) as f64 - truth).collect();
        eprintln!("upstairs frame {k}: riser errors {errs:.2?} mm");
        assert!(errs.iter().all(|e| e.abs() <= 5.0), "frame {k}: riser errors {errs:?} mm");
    }
}

#[test]
fn flat_floor_has_a_single_level() {
    let (frames, _) = levels("flat");
    for (k, lv) in frames.iter().enumerate() {
        assert_eq!(lv.len(), 1, "frame {k}: {lv:?}");
    }
}

#[test]
fn downstairs_has_a_level_one_riser_below_the_floor() {
    let (frames, risers) = levels("downstairs");
    let (lo, hi) = risers.iter().fold((f64::MAX, f64::MIN), |(a, b), r| (a.min(*r), b.max(*r)));
    for (k, lv) in frames.iter().enumerate() {
        let f = floor_index(lv);
        assert!(f > 0, "frame {k}: nothing below the floor: {lv:?}");
        let drop = (lv[f].height_mm - lv[f - 1].height_mm) as f64;
        assert!(drop > lo - 5.0 && drop < hi + 5.0, "frame {k}: first step down {drop:.1} mm, risers {lo}–{hi}");
    }
}

/// The chained analyser's verdict on every TOF frame of `name`, with eq. 3's.
fn verdicts(name: &str) -> Vec<stairsense::depth::DepthResult> {
    use stairsense::depth::{DepthAnalyzer, DepthOptions};
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("hw-mocks/dumps/{name}.mcap"));
    let reader = DumpReader::open(&path).unwrap();
    let rig = reader.info().rig.clone().unwrap();
    let mut a = DepthAnalyzer::new(&rig.tof, &rig.pol_from_tof, DepthOptions::default());
    let mut out = Vec::new();
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec.unwrap() {
            if meta.stream == StreamId::TofDepth {
                let depth: Vec<u16> = data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
                out.push(a.analyse(&depth).unwrap());
            }
        }
    }
    out
}

#[test]
fn the_level_rule_gives_the_scene_verdicts() {
    use stairsense::depth::{NoStairs, Verdict};
    for (name, want) in [("upstairs", Verdict::Upstairs), ("downstairs", Verdict::Downstairs), ("flat", Verdict::None)]
    {
        for (k, r) in verdicts(name).iter().enumerate() {
            eprintln!(
                "{name} frame {k}: verdict {:?} ({:?}), eq. 3 {:?}, risers {:?}",
                r.verdict,
                r.reason,
                r.eq3,
                r.model.as_ref().map(|m| m.steps.iter().map(|s| s.riser_mm).collect::<Vec<_>>())
            );
            assert_eq!(r.verdict, want, "{name} frame {k}: {r:?}");
            if want == Verdict::None {
                assert_eq!(r.reason, NoStairs::SingleLevel);
            }
        }
    }
}
