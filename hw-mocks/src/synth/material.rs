//! Surface materials: procedural albedo (hash value noise, deterministic), the
//! refractive index, and optional glossy patches.

use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) enum Albedo {
    /// base ± contrast of fractal value noise; `scale_mm` is the coarsest octave.
    Noise { base: f32, contrast: f32, scale_mm: f32, octaves: u32, seed: u32 },
    /// A checkerboard of `nx`×`ny` squares starting at local (0, 0); square (0, 0)
    /// is dark; outside the squares (the margin) it is `light`.
    Checker { square_mm: f32, nx: u32, ny: u32, dark: f32, light: f32 },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct Material {
    pub name: &'static str,
    pub albedo: Albedo,
    /// Refractive index (diffuse and specular Fresnel).
    pub n: f32,
    /// Strength of the glossy (specular environment) term inside patches, 0 = matte.
    pub gloss: f32,
    /// Size of the glossy patches, mm.
    pub patch_mm: f32,
}

impl Material {
    pub fn matte(name: &'static str, albedo: Albedo, n: f32) -> Material {
        Material { name, albedo, n, gloss: 0.0, patch_mm: 400.0 }
    }

    /// Albedo at surface coordinates (mm).
    #[inline]
    pub fn albedo_at(&self, x: f32, y: f32) -> f32 {
        match self.albedo {
            Albedo::Noise { base, contrast, scale_mm, octaves, seed } => {
                let mut sum = 0.0;
                let mut amp = 1.0;
                let mut norm = 0.0;
                let mut f = 1.0 / scale_mm;
                for o in 0..octaves {
                    sum += amp
                        * (value_noise(
                            x * f,
                            y * f,
                            seed.wrapping_add(o.wrapping_mul(0x9E37_79B9)).rotate_left(o * 7),
                        ) - 0.5);
                    norm += amp;
                    amp *= 0.55;
                    f *= 3.1;
                }
                (base + 2.0 * contrast * sum / norm.max(1e-6)).clamp(0.02, 0.95)
            }
            Albedo::Checker { square_mm, nx, ny, dark, light } => {
                let i = fast_floor(x / square_mm);
                let j = fast_floor(y / square_mm);
                if i >= 0.0 && j >= 0.0 && i < nx as f32 && j < ny as f32 {
                    if ((i as u32) + (j as u32)).is_multiple_of(2) {
                        dark
                    } else {
                        light
                    }
                } else {
                    light
                }
            }
        }
    }

    /// Albedo averaged over the box [x ± wx] × [y ± wy] (mm): the checker is
    /// filtered exactly (separable square waves), so edges and corners are
    /// antialiased as a real pixel integrates them; other albedos are point-sampled.
    #[inline]
    pub fn albedo_filtered(&self, x: f32, y: f32, wx: f32, wy: f32) -> f32 {
        match self.albedo {
            Albedo::Checker { square_mm, nx, ny, dark, light } => {
                let (fx_in, fx_sq) = box_square_wave(x, wx, square_mm, nx as f32 * square_mm);
                let (fy_in, fy_sq) = box_square_wave(y, wy, square_mm, ny as f32 * square_mm);
                // Dark where inside both ranges and s(x)·s(y) = +1.
                let p_dark = 0.5 * (fx_in * fy_in + fx_sq * fy_sq);
                light - (light - dark) * p_dark
            }
            Albedo::Noise { .. } => self.albedo_at(x, y),
        }
    }

    /// Glossy weight (0..gloss) at surface coordinates: smooth patches covering about a third of the surface.
    #[inline]
    pub fn gloss_at(&self, x: f32, y: f32) -> f32 {
        if self.gloss <= 0.0 {
            return 0.0;
        }
        let f = 1.0 / self.patch_mm;
        let v = value_noise(x * f + 17.3, y * f - 5.1, 0x51A7);
        let t = ((v - 0.6) / 0.15).clamp(0.0, 1.0);
        self.gloss * t * t * (3.0 - 2.0 * t)
    }
}

/// Box averages over [x − w, x + w] of the indicator of [0, len) and of the
/// square wave on it (+1 on even squares of size `sq`, −1 on odd, 0 outside).
#[inline]
fn box_square_wave(x: f32, w: f32, sq: f32, len: f32) -> (f32, f32) {
    // ∫₀^a of the square wave: a triangle wave of period 2·sq.
    let tri = |a: f32| {
        let a = a.clamp(0.0, len);
        let m = a - 2.0 * sq * fast_floor(a / (2.0 * sq));
        if m < sq {
            m
        } else {
            2.0 * sq - m
        }
    };
    if w <= 1e-6 {
        let inside = if (0.0..len).contains(&x) { 1.0 } else { 0.0 };
        let s = if fast_floor(x / sq) as i32 % 2 == 0 { 1.0 } else { -1.0 };
        return (inside, inside * s);
    }
    let (a, b) = (x - w, x + w);
    let inside = (b.clamp(0.0, len) - a.clamp(0.0, len)) / (2.0 * w);
    (inside, (tri(b) - tri(a)) / (2.0 * w))
}

/// floor() without a libm call (baseline x86-64 has no SSE4.1 `roundss`);
/// exact for |x| < 2³¹.
#[inline(always)]
pub(crate) fn fast_floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

const fn hash2(ix: u32, iy: u32, seed: u32) -> u32 {
    let mut h = ix.wrapping_mul(0x8DA6_B343) ^ iy.wrapping_mul(0xD816_3841) ^ seed.wrapping_mul(0xCB1A_B31F);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297A_2D39);
    h ^= h >> 15;
    h
}

const LATTICE_BITS: u32 = 8;
const LATTICE_N: usize = 1 << LATTICE_BITS;
const LATTICE_MASK: i32 = LATTICE_N as i32 - 1;

/// Random lattice values (a 256×256 table, built at compile time): value
/// noise from a table lookup is several times cheaper than hashing each corner.
static LATTICE: [u8; LATTICE_N * LATTICE_N] = {
    let mut t = [0u8; LATTICE_N * LATTICE_N];
    let mut i = 0;
    while i < LATTICE_N * LATTICE_N {
        t[i] = (hash2((i % LATTICE_N) as u32, (i / LATTICE_N) as u32, 0x5EED) >> 24) as u8;
        i += 1;
    }
    t
};

/// Smooth value noise in [0, 1] on a unit lattice (period 256 cells; `seed`
/// shifts the lattice so that octaves and materials differ).
#[inline]
pub(crate) fn value_noise(x: f32, y: f32, seed: u32) -> f32 {
    let xf = fast_floor(x);
    let yf = fast_floor(y);
    let ix = (xf as i32).wrapping_add((seed & 0xFF) as i32);
    let iy = (yf as i32).wrapping_add(((seed >> 8) & 0xFF) as i32);
    let fx = x - xf;
    let fy = y - yf;
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let x0 = (ix & LATTICE_MASK) as usize;
    let x1 = (ix.wrapping_add(1) & LATTICE_MASK) as usize;
    let y0 = ((iy & LATTICE_MASK) as usize) << LATTICE_BITS;
    let y1 = ((iy.wrapping_add(1) & LATTICE_MASK) as usize) << LATTICE_BITS;
    const S: f32 = 1.0 / 255.0;
    let a = LATTICE[y0 | x0] as f32 * S;
    let b = LATTICE[y0 | x1] as f32 * S;
    let c = LATTICE[y1 | x0] as f32 * S;
    let d = LATTICE[y1 | x1] as f32 * S;
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}
