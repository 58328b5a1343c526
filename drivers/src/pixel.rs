//! GenICam PFNC pixel formats that stairsense accepts, and their payload sizes.

use serde::{Deserialize, Serialize};

/// A pixel format by its PFNC code. Only the formats the sensors here deliver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// 8 bits per pixel.
    Mono8,
    /// 10 significant bits in a little-endian u16, high bits zero.
    Mono10,
    /// 12 significant bits in a little-endian u16, high bits zero.
    Mono12,
    /// 16 bits, little-endian (TOF IR).
    Mono16,
    /// GigE Vision legacy packing: 2 pixels in 3 bytes, MSBs first.
    Mono12Packed,
    /// GenICam packing: 2 pixels in 3 bytes, LSB-first bit stream.
    Mono12p,
    /// 16-bit depth in millimetres (TOF depth).
    Coord3dC16,
}

/// Why a PFNC code was not accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unsupported pixel format 0x{0:08X} (supported: Mono8, Mono10, Mono12, Mono16, Mono12Packed, Mono12p, Coord3D_C16)"
)]
pub struct UnsupportedPixelFormat(pub u32);

impl PixelFormat {
    pub const ALL: [PixelFormat; 7] = [
        PixelFormat::Mono8,
        PixelFormat::Mono10,
        PixelFormat::Mono12,
        PixelFormat::Mono16,
        PixelFormat::Mono12Packed,
        PixelFormat::Mono12p,
        PixelFormat::Coord3dC16,
    ];

    /// The PFNC code, as GenICam devices report it.
    pub const fn pfnc(self) -> u32 {
        match self {
            PixelFormat::Mono8 => 0x0108_0001,
            PixelFormat::Mono10 => 0x0110_0003,
            PixelFormat::Mono12 => 0x0110_0005,
            PixelFormat::Mono16 => 0x0110_0007,
            PixelFormat::Mono12Packed => 0x010C_0006,
            PixelFormat::Mono12p => 0x010C_0047,
            PixelFormat::Coord3dC16 => 0x0110_00B8,
        }
    }

    pub fn from_pfnc(code: u32) -> Result<Self, UnsupportedPixelFormat> {
        Self::ALL.into_iter().find(|f| f.pfnc() == code).ok_or(UnsupportedPixelFormat(code))
    }

    /// Significant bits per pixel value.
    pub const fn significant_bits(self) -> u32 {
        match self {
            PixelFormat::Mono8 => 8,
            PixelFormat::Mono10 => 10,
            PixelFormat::Mono12 | PixelFormat::Mono12Packed | PixelFormat::Mono12p => 12,
            PixelFormat::Mono16 | PixelFormat::Coord3dC16 => 16,
        }
    }

    /// Bits each pixel occupies in the payload.
    pub const fn bits_per_pixel(self) -> u32 {
        match self {
            PixelFormat::Mono8 => 8,
            PixelFormat::Mono12Packed | PixelFormat::Mono12p => 12,
            _ => 16,
        }
    }

    /// Exact payload size of a `width`×`height` image, or `None` when a packed
    /// format cannot hold that many pixels in whole bytes (odd pixel count).
    pub fn payload_len(self, width: u32, height: u32) -> Option<usize> {
        let pixels = (width as u64).checked_mul(height as u64)?;
        let bits = pixels.checked_mul(self.bits_per_pixel() as u64)?;
        if bits % 8 != 0 {
            return None;
        }
        usize::try_from(bits / 8).ok()
    }

    /// Row stride in bytes, as sensor_msgs/Image's `step`.
    pub fn row_bytes(self, width: u32) -> u32 {
        (width as u64 * self.bits_per_pixel() as u64).div_ceil(8) as u32
    }

    /// The sensor_msgs/Image `encoding` string. Packed formats have no ROS
    /// name; they keep their PFNC name so tools at least show what they are.
    pub const fn ros_encoding(self) -> &'static str {
        match self {
            PixelFormat::Mono8 => "mono8",
            PixelFormat::Mono10 | PixelFormat::Mono12 | PixelFormat::Mono16 => "mono16",
            PixelFormat::Mono12Packed => "mono12packed",
            PixelFormat::Mono12p => "mono12p",
            PixelFormat::Coord3dC16 => "16UC1",
        }
    }

    /// The GenICam name.
    pub const fn name(self) -> &'static str {
        match self {
            PixelFormat::Mono8 => "Mono8",
            PixelFormat::Mono10 => "Mono10",
            PixelFormat::Mono12 => "Mono12",
            PixelFormat::Mono16 => "Mono16",
            PixelFormat::Mono12Packed => "Mono12Packed",
            PixelFormat::Mono12p => "Mono12p",
            PixelFormat::Coord3dC16 => "Coord3D_C16",
        }
    }
}

impl std::fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pfnc_round_trip_and_sizes() {
        for f in PixelFormat::ALL {
            assert_eq!(PixelFormat::from_pfnc(f.pfnc()), Ok(f));
        }
        assert_eq!(PixelFormat::from_pfnc(0x0108_0008), Err(UnsupportedPixelFormat(0x0108_0008)));
        assert_eq!(PixelFormat::Mono8.payload_len(2448, 2048), Some(2448 * 2048));
        assert_eq!(PixelFormat::Mono12.payload_len(2448, 2048), Some(2448 * 2048 * 2));
        assert_eq!(PixelFormat::Mono12p.payload_len(2448, 2048), Some(2448 * 2048 * 3 / 2));
        assert_eq!(PixelFormat::Mono12p.payload_len(3, 1), None);
        assert_eq!(PixelFormat::Mono12p.row_bytes(2448), 3672);
    }
}
