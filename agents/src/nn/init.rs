//! Seeded parameter initialisation: candle's CPU initialisers draw from an unseeded
//! generator, and training must be reproducible from its `--seed`.

use rand::Rng;

/// How a parameter tensor starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// Uniform in `(-bound, bound)`.
    Uniform {
        /// Half the width of the interval.
        bound: f64,
    },
    /// Normal with mean 0.
    Normal {
        /// The standard deviation.
        std: f64,
    },
    /// Every entry the same value.
    Const(f64),
    /// The bias of an LSTM layer of `hidden` units (gates input, forget, cell, output): 1 on
    /// the forget gate, 0 elsewhere, so that the cell keeps its memory early in training.
    ForgetGate {
        /// Units per gate.
        hidden: usize,
    },
}

impl Init {
    /// Uniform in ±1/√`fan_in`, PyTorch's default for linear and recurrent layers.
    pub fn fan_in(fan_in: usize) -> Self {
        Init::Uniform {
            bound: 1.0 / (fan_in as f64).sqrt(),
        }
    }

    /// `n` values, drawn from `rng` in order (constants draw nothing).
    pub fn draw(self, n: usize, rng: &mut impl Rng) -> Vec<f32> {
        match self {
            Init::Uniform { bound } => (0..n)
                .map(|_| rng.random_range(-bound..bound) as f32)
                .collect(),
            Init::Normal { std } => (0..n)
                .map(|_| (standard_normal(rng) * std) as f32)
                .collect(),
            Init::Const(c) => vec![c as f32; n],
            Init::ForgetGate { hidden } => (0..n)
                .map(|i| f32::from(u8::from((hidden..2 * hidden).contains(&i))))
                .collect(),
        }
    }
}

/// A standard normal draw (Box–Muller from two uniforms). Every seeded initialisation and
/// noise stream of the shipped checkpoints was drawn this way; `rand_distr`'s ziggurat
/// sampler draws other numbers from the same generator, so it would change every
/// checkpoint that a `train` command reproduces.
pub fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn draws_are_seeded_and_shaped() {
        let draw = |init: Init| init.draw(1000, &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(draw(Init::fan_in(4)), draw(Init::fan_in(4)));
        assert!(draw(Init::fan_in(4)).iter().all(|v| v.abs() < 0.5));
        let normal = draw(Init::Normal { std: 2.0 });
        let mean = normal.iter().sum::<f32>() / 1000.0;
        let var = normal.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / 1000.0;
        assert!(
            mean.abs() < 0.2 && (var.sqrt() - 2.0).abs() < 0.2,
            "{mean} {var}"
        );
        let bias = Init::ForgetGate { hidden: 2 }.draw(8, &mut ChaCha8Rng::seed_from_u64(0));
        assert_eq!(bias, [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(draw(Init::Const(0.5))[999], 0.5);
    }
}
