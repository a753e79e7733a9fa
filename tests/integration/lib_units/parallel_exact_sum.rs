//! Unit tests of `src/parallel/exact_sum.rs`.

use mph::parallel::exact_sum::*;

fn sum(values: &[f64]) -> f64 {
    let mut s = ExactSum::new();
    values.iter().for_each(|&v| s.add(v));
    s.value()
}

#[test]
fn cancellation_that_floating_point_loses_is_kept() {
    assert_eq!(sum(&[1e16, 1.0, -1e16]), 1.0);
    assert_eq!(sum(&[1e300, 1e-300, -1e300]), 1e-300);
    // The three doubles nearest 0.1, 0.2, 0.3 add up to 2^-55 exactly.
    assert_eq!(sum(&[0.1, 0.2, -0.3]), 2f64.powi(-55));
    assert_eq!(sum(&[]), 0.0);
    assert_eq!(sum(&[-2.5]), -2.5);
    assert_eq!(
        sum(&[f64::MIN_POSITIVE / 4.0, f64::MIN_POSITIVE / 4.0]),
        f64::MIN_POSITIVE / 2.0
    );
    assert_eq!(sum(&[f64::MAX, -f64::MAX, 3.0]), 3.0);
}

#[test]
fn rounds_to_nearest_even_like_a_single_addition() {
    // For two doubles the exact sum rounded once is what the hardware addition gives.
    let mut s = 0x2545F4914F6CDD1Du64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        let mag = ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0;
        mag * 2f64.powi((s % 80) as i32 - 40)
    };
    for _ in 0..20000 {
        let (a, b) = (next(), next());
        assert_eq!(sum(&[a, b]).to_bits(), (a + b).to_bits(), "{a:e} + {b:e}");
    }
}

#[test]
fn integers_sum_exactly_in_any_order_and_any_split() {
    // Integers below 2^40 and their sums are exact in f64 and in i64: a reference.
    let values: Vec<f64> = (0..10_000)
        .map(|i: i64| ((i * 7919) % 1_000_003 - 500_000) as f64 * 1024.0)
        .collect();
    let reference: i64 = values.iter().map(|&v| v as i64).sum();
    assert_eq!(sum(&values), reference as f64);
    let mut reversed = values.clone();
    reversed.reverse();
    assert_eq!(sum(&reversed), reference as f64);
}

#[test]
fn merged_pieces_give_the_bits_of_the_whole_for_any_split() {
    let values: Vec<f64> = (0..5000)
        .map(|i| ((i as f64) * 0.7).sin() * 10f64.powi(i % 13 - 6))
        .collect();
    let whole = sum(&values);
    for pieces in [2, 3, 4, 7] {
        let mut total = ExactSum::new();
        let mut words = [0i64; WORDS];
        for piece in values.chunks(values.len().div_ceil(pieces)) {
            let mut s = ExactSum::new();
            piece.iter().for_each(|&v| s.add(v));
            total.merge(&s);
            // The wire format: words summed as an MPI_SUM reduction would.
            for (w, p) in words.iter_mut().zip(s.to_words()) {
                *w += p;
            }
        }
        assert_eq!(total.value().to_bits(), whole.to_bits(), "{pieces} pieces");
        assert_eq!(
            ExactSum::from_words(&words).value().to_bits(),
            whole.to_bits()
        );
    }
    // And close to the plain sum (which rounds at every addition).
    let naive: f64 = values.iter().sum();
    assert!((naive - whole).abs() <= 1e-12 * values.iter().map(|v| v.abs()).sum::<f64>());
}

#[test]
fn exact_dot_does_not_depend_on_the_thread_count() {
    let a: Vec<f64> = (0..20_000).map(|i| (i as f64 * 0.37).cos()).collect();
    let b: Vec<f64> = (0..20_000).map(|i| (i as f64 * 0.11).sin() * 1e3).collect();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let three = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    let v1 = one.install(|| exact_dot(&a, &b).value());
    let v3 = three.install(|| exact_dot(&a, &b).value());
    assert_eq!(v1.to_bits(), v3.to_bits());
    let products: Vec<f64> = a.iter().zip(&b).map(|(p, q)| p * q).collect();
    assert_eq!(v1.to_bits(), sum(&products).to_bits());
}

#[test]
fn non_finite_values_give_nan_or_infinity() {
    assert!(sum(&[1.0, f64::NAN]).is_nan());
    assert!(sum(&[f64::INFINITY, f64::NEG_INFINITY]).is_nan());
    assert_eq!(sum(&[1.0, f64::INFINITY]), f64::INFINITY);
    assert_eq!(sum(&[f64::NEG_INFINITY, -1.0]), f64::NEG_INFINITY);
}
