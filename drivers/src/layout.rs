//! The 2×2 polarizer mosaic as data: which angle sits at each superpixel cell.
//!
//! The layout is a config value (FIELD-NOTES §1): vendors disagree on it, and
//! ReverseX/ReverseY and odd ROI offsets change it.

use serde::{Deserialize, Serialize};

/// A polarizer angle of the IMX250MZR mosaic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Angle {
    #[serde(rename = "0")]
    A0,
    #[serde(rename = "45")]
    A45,
    #[serde(rename = "90")]
    A90,
    #[serde(rename = "135")]
    A135,
}

impl Angle {
    pub const ALL: [Angle; 4] = [Angle::A0, Angle::A45, Angle::A90, Angle::A135];

    pub const fn degrees(self) -> u16 {
        match self {
            Angle::A0 => 0,
            Angle::A45 => 45,
            Angle::A90 => 90,
            Angle::A135 => 135,
        }
    }

    /// Index into `[I0, I45, I90, I135]`.
    pub const fn index(self) -> usize {
        match self {
            Angle::A0 => 0,
            Angle::A45 => 1,
            Angle::A90 => 2,
            Angle::A135 => 3,
        }
    }

    pub fn from_degrees(deg: u16) -> Option<Angle> {
        Angle::ALL.into_iter().find(|a| a.degrees() == deg)
    }

    /// The orthogonal analyser angle.
    pub const fn orthogonal(self) -> Angle {
        match self {
            Angle::A0 => Angle::A90,
            Angle::A45 => Angle::A135,
            Angle::A90 => Angle::A0,
            Angle::A135 => Angle::A45,
        }
    }
}

/// Angles at (row 0, col 0), (0, 1), (1, 0), (1, 1) of each superpixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "[u16; 4]", into = "[u16; 4]")]
pub struct MosaicLayout {
    cells: [Angle; 4],
}

/// A layout that is not a permutation of 0/45/90/135 with orthogonal diagonals.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "invalid mosaic layout {0:?}: need each of 0, 45, 90, 135 once, row-major, with orthogonal angles on the diagonals"
)]
pub struct InvalidLayout(pub [u16; 4]);

impl MosaicLayout {
    /// Sony IMX250MZR as polanalyser, FLIR, JAI, Lucid and Stemmer decode it.
    pub const IMX250MZR: MosaicLayout = MosaicLayout { cells: [Angle::A90, Angle::A45, Angle::A135, Angle::A0] };

    /// The same sensor read rotated by 180° (seen in one Daheng project).
    pub const IMX250MZR_ROT180: MosaicLayout = MosaicLayout { cells: [Angle::A0, Angle::A135, Angle::A45, Angle::A90] };

    /// Builds a layout from row-major angles in degrees.
    pub fn from_degrees(deg: [u16; 4]) -> Result<Self, InvalidLayout> {
        let mut cells = [Angle::A0; 4];
        for (cell, d) in cells.iter_mut().zip(deg) {
            *cell = Angle::from_degrees(d).ok_or(InvalidLayout(deg))?;
        }
        let mut seen = [false; 4];
        for c in cells {
            seen[c.index()] = true;
        }
        // The diagonals of a real mosaic hold orthogonal pairs (FIELD-NOTES §1).
        if !seen.iter().all(|s| *s) || cells[0].orthogonal() != cells[3] {
            return Err(InvalidLayout(deg));
        }
        Ok(MosaicLayout { cells })
    }

    pub fn degrees(&self) -> [u16; 4] {
        self.cells.map(Angle::degrees)
    }

    /// The angle at pixel (`row`, `col`) of the full-resolution mosaic.
    #[inline]
    pub fn angle_at(&self, row: usize, col: usize) -> Angle {
        self.cells[((row & 1) << 1) | (col & 1)]
    }

    /// Row-major cell (0..4) that holds `angle`.
    pub fn cell_of(&self, angle: Angle) -> usize {
        let mut i = 0;
        while i < 4 {
            if self.cells[i] == angle {
                return i;
            }
            i += 1;
        }
        0 // unreachable for a validated layout: every angle appears once
    }

    /// The layout a device delivers after mirroring and ROI offsets. Mirroring
    /// an even-sized sensor or starting the ROI on an odd column swaps the
    /// columns of every superpixel; likewise for rows.
    pub fn adjusted(self, reverse_x: bool, reverse_y: bool, offset_x: u32, offset_y: u32) -> Self {
        let swap_cols = reverse_x ^ (offset_x % 2 == 1);
        let swap_rows = reverse_y ^ (offset_y % 2 == 1);
        let [a, b, c, d] = self.cells;
        let cells = match (swap_rows, swap_cols) {
            (false, false) => [a, b, c, d],
            (false, true) => [b, a, d, c],
            (true, false) => [c, d, a, b],
            (true, true) => [d, c, b, a],
        };
        MosaicLayout { cells }
    }

    /// Every valid layout (8: the orthogonal-diagonal permutations).
    pub fn all() -> Vec<MosaicLayout> {
        let mut out = Vec::new();
        for a in Angle::ALL {
            for b in Angle::ALL {
                let deg = [a.degrees(), b.degrees(), b.orthogonal().degrees(), a.orthogonal().degrees()];
                if let Ok(l) = MosaicLayout::from_degrees(deg) {
                    out.push(l);
                }
            }
        }
        out
    }
}

impl Default for MosaicLayout {
    fn default() -> Self {
        MosaicLayout::IMX250MZR
    }
}

impl TryFrom<[u16; 4]> for MosaicLayout {
    type Error = InvalidLayout;
    fn try_from(v: [u16; 4]) -> Result<Self, Self::Error> {
        MosaicLayout::from_degrees(v)
    }
}

impl From<MosaicLayout> for [u16; 4] {
    fn from(l: MosaicLayout) -> Self {
        l.degrees()
    }
}

impl std::fmt::Display for MosaicLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [a, b, c, d] = self.degrees();
        write!(f, "{a}/{b} over {c}/{d}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts() {
        assert_eq!(MosaicLayout::IMX250MZR.angle_at(0, 0), Angle::A90);
        assert_eq!(MosaicLayout::IMX250MZR.angle_at(3, 3), Angle::A0);
        assert_eq!(MosaicLayout::IMX250MZR.adjusted(true, true, 0, 0), MosaicLayout::IMX250MZR_ROT180);
        assert_eq!(MosaicLayout::IMX250MZR.adjusted(true, false, 1, 0), MosaicLayout::IMX250MZR);
        assert_eq!(MosaicLayout::all().len(), 8);
        assert!(MosaicLayout::from_degrees([90, 0, 135, 45]).is_err());
        assert!(MosaicLayout::from_degrees([90, 45, 45, 0]).is_err());
        let s = serde_json::to_string(&MosaicLayout::IMX250MZR).unwrap();
        assert_eq!(s, "[90,45,135,0]");
    }
}
