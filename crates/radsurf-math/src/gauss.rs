//! Gauss-Legendre nodes and weights on `[-1, 1]`, computed once by Newton iteration on the
//! Legendre polynomials (the classic Golub-Welsch-free construction) and cached.

use std::sync::OnceLock;

/// Nodes and weights of one rule.
#[derive(Debug, Clone)]
pub struct Rule {
    /// Abscissae in `[-1, 1]`, ascending.
    pub nodes: Vec<f64>,
    /// Weights, summing to 2.
    pub weights: Vec<f64>,
}

/// Computes the `n`-point Gauss-Legendre rule.
pub fn rule(n: usize) -> Rule {
    assert!(n >= 1, "a Gauss-Legendre rule needs at least one node");
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    let nf = n as f64;
    for i in 0..n.div_ceil(2) {
        // Tricomi's initial guess for the i-th root (descending).
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (p, d) = legendre_and_derivative(n, x);
            dp = d;
            let dx = p / d;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let (_, d) = legendre_and_derivative(n, x);
        dp = if d != 0.0 { d } else { dp };
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        nodes[i] = -x;
        nodes[n - 1 - i] = x;
        weights[i] = w;
        weights[n - 1 - i] = w;
    }
    if n % 2 == 1 {
        nodes[n / 2] = 0.0;
    }
    Rule { nodes, weights }
}

fn legendre_and_derivative(n: usize, x: f64) -> (f64, f64) {
    let mut p0 = 1.0;
    let mut p1 = x;
    for k in 2..=n {
        let kf = k as f64;
        let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
        p0 = p1;
        p1 = p2;
    }
    let nf = n as f64;
    let d = nf * (x * p1 - p0) / (x * x - 1.0);
    (p1, d)
}

/// Fixed-size rule with the node count as a type parameter, for loops the compiler can unroll.
#[derive(Debug, Clone, Copy)]
pub struct FixedRule<const N: usize> {
    /// Abscissae in `[-1, 1]`.
    pub nodes: [f64; N],
    /// Weights.
    pub weights: [f64; N],
}

impl<const N: usize> FixedRule<N> {
    fn compute() -> Self {
        let r = rule(N);
        let mut nodes = [0.0; N];
        let mut weights = [0.0; N];
        nodes.copy_from_slice(&r.nodes);
        weights.copy_from_slice(&r.weights);
        Self { nodes, weights }
    }
}

macro_rules! cached_rule {
    ($name:ident, $n:expr) => {
        /// The cached rule of this many nodes.
        pub fn $name() -> &'static FixedRule<$n> {
            static CELL: OnceLock<FixedRule<$n>> = OnceLock::new();
            CELL.get_or_init(FixedRule::<$n>::compute)
        }
    };
}

cached_rule!(gl8, 8);
cached_rule!(gl12, 12);
cached_rule!(gl16, 16);
cached_rule!(gl24, 24);
cached_rule!(gl32, 32);
cached_rule!(gl64, 64);

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn integrates_polynomials_exactly() {
        for n in [1usize, 2, 5, 8, 16, 33, 64] {
            let r = rule(n);
            let sum: f64 = r.weights.iter().sum();
            assert_relative_eq!(sum, 2.0, epsilon = 1e-13);
            // x^(2n-2) integrates to 2/(2n-1) on [-1, 1].
            let k = 2 * n as i32 - 2;
            let q: f64 = r
                .nodes
                .iter()
                .zip(&r.weights)
                .map(|(x, w)| w * x.powi(k))
                .sum();
            assert_relative_eq!(q, 2.0 / f64::from(k + 1), epsilon = 1e-13);
        }
    }

    #[test]
    fn integrates_exponential() {
        let r = gl16();
        let q: f64 = r
            .nodes
            .iter()
            .zip(&r.weights)
            .map(|(x, w)| w * x.exp())
            .sum();
        assert_relative_eq!(q, 1f64.exp() - (-1f64).exp(), epsilon = 1e-14);
    }
}
cached_rule!(gl4, 4);
cached_rule!(gl6, 6);
cached_rule!(gl10, 10);
cached_rule!(gl20, 20);
