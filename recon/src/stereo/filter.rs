//! Small-region ("speckle") filter: mismatches in weakly textured or
//! occluded areas form small islands of consistent-looking disparity; a
//! region smaller than the minimum becomes a hole.

/// Flood-fills 4-connected regions whose neighbours differ by at most
/// `max_diff` and turns those under `min_region` pixels into NaN. `labels`
/// (`w × h`) and `members` (capacity `w × h`) are preallocated scratch.
pub(crate) fn filter_speckles(
    disp: &mut [f32],
    w: usize,
    h: usize,
    max_diff: f32,
    min_region: usize,
    labels: &mut [u8],
    members: &mut Vec<u32>,
) {
    let n = w * h;
    let labels = &mut labels[..n];
    labels.fill(0);
    if min_region <= 1 {
        return;
    }
    for seed in 0..n {
        if labels[seed] != 0 || disp[seed].is_nan() {
            continue;
        }
        members.clear();
        members.push(seed as u32);
        labels[seed] = 1;
        let mut head = 0;
        while head < members.len() {
            let p = members[head] as usize;
            head += 1;
            let (x, y) = (p % w, p / w);
            let dv = disp[p];
            let mut visit = |q: usize, members: &mut Vec<u32>| {
                if labels[q] == 0 && !disp[q].is_nan() && (disp[q] - dv).abs() <= max_diff {
                    labels[q] = 1;
                    members.push(q as u32);
                }
            };
            if x > 0 {
                visit(p - 1, members);
            }
            if x + 1 < w {
                visit(p + 1, members);
            }
            if y > 0 {
                visit(p - w, members);
            }
            if y + 1 < h {
                visit(p + w, members);
            }
        }
        if members.len() < min_region {
            for &q in members.iter() {
                disp[q as usize] = f32::NAN;
            }
        }
    }
}
