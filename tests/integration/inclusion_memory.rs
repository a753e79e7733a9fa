//! The memory of the 3D inclusions case (issue 14, docs/solver.md "Material contrast in 3D:
//! memory (session 15)"), on the small 3D inclusions case of `rigid_deflation`:
//! - the kept factors' check multiplies with A masked to the blocks' rows
//!   (`patch::masked_product`) instead of a copy of A_bb: the product is A_bb x_S computed
//!   independently here;
//! - a smoother's factors released before the refactor free their bytes and keep ω;
//! - the f32 cycle values freed after a solve and rounded again give the same product bits;
//! - a step of an assembled operator frees the neighbour lists' unit vectors once A is
//!   assembled, and the geometry formed from the positions is the stored one bit for bit;
//! - the pre-flight estimate of the inclusions' sparse factors is the built factors' bytes.

use super::rigid_deflation::{small_case, small_system};
use crate::common;

use mph::case::parse_case;
use mph::linalg::simd::SimdKernel;
use mph::linalg::sym_csr::SymmetricBlockCsr;
use mph::linalg::sym_csr_f32::SymmetricValuesF32;
use mph::memory::InclusionFactors;
use mph::multigrid::patch::masked_product;
use mph::multigrid::{inclusion_blocks, ContrastResponse, MultigridParams};
use mph::simulation::Simulation;

/// The 3D contrast response's parameters (deflation and inclusion blocks).
fn params() -> MultigridParams {
    MultigridParams {
        material_contrast: ContrastResponse::Off,
        rigid_deflation: true,
        inclusion_blocks: true,
        ..MultigridParams::smoothed_chebyshev()
    }
}

#[test]
fn the_masked_product_is_a_bb_times_x() {
    let sys = small_system();
    let blocks = inclusion_blocks::build(&sys.a, &params(), None)
        .expect("SPD blocks")
        .expect("the small case has inclusions");
    let mut inside = vec![false; sys.a.n];
    for p in 0..blocks.patch_count() {
        for &i in blocks.patch_rows(p) {
            inside[i as usize] = true;
        }
    }
    let in_blocks = inside.iter().filter(|&&s| s).count();
    assert!(
        in_blocks > 0 && in_blocks < sys.a.n,
        "{in_blocks} of {}",
        sys.a.n
    );
    // x zero off S, as the power iteration's vectors are after its first step.
    let mut x = common::Rng::new(7).vector(sys.a.n * 3, 1.0);
    for (xi, &s) in x.chunks_exact_mut(3).zip(&inside) {
        if !s {
            xi.fill(0.0);
        }
    }
    // Both the full rows and the solve's triangle (what the run passes).
    let upper = SymmetricBlockCsr::new(&sys.a);
    let mut lower = mph::linalg::sym_rows::LowerIndex::default();
    lower.assign(&upper);
    let rows = mph::linalg::sym_rows::SymmetricRows::new(&upper, &lower);
    let mut y_full = vec![f64::NAN; x.len()];
    let mut y_upper = vec![f64::NAN; x.len()];
    masked_product(&sys.a, &inside, &x, &mut y_full);
    masked_product(&rows, &inside, &x, &mut y_upper);
    // A_bb x_S, summed here block by block over the columns in S only.
    let mut want = vec![0.0; x.len()];
    let mut scale = 0.0f64;
    for i in (0..sys.a.n).filter(|&i| inside[i]) {
        for k in sys.a.row_ptr[i]..sys.a.row_ptr[i + 1] {
            let j = sys.a.col[k] as usize;
            if !inside[j] {
                continue;
            }
            for r in 0..3 {
                for c in 0..3 {
                    want[i * 3 + r] += sys.a.val[k][r][c] * x[j * 3 + c];
                }
            }
        }
    }
    for v in &want {
        scale = scale.max(v.abs());
    }
    for (what, y) in [("full rows", &y_full), ("triangle", &y_upper)] {
        for (i, (&got, &w)) in y.iter().zip(&want).enumerate() {
            if inside[i / 3] {
                assert!(
                    (got - w).abs() <= 1e-12 * scale,
                    "{what}, {i}: {got} vs {w}"
                );
            } else {
                assert_eq!(
                    got.to_bits(),
                    0.0f64.to_bits(),
                    "{what}, {i}: off the blocks"
                );
            }
        }
    }
}

#[test]
fn released_factors_free_their_bytes_and_keep_omega() {
    let sys = small_system();
    let mut blocks = inclusion_blocks::build(&sys.a, &params(), None)
        .expect("SPD blocks")
        .expect("the small case has inclusions");
    let (omega, bytes) = (blocks.omega, blocks.heap_bytes());
    let factors: usize = (0..blocks.patch_count())
        .map(|p| blocks.factor(p).heap_bytes())
        .sum();
    assert!(factors > bytes / 2, "{factors} of {bytes}");
    blocks.release_factors();
    assert_eq!(blocks.patch_count(), 0);
    assert!(
        blocks.heap_bytes() < 64,
        "{} bytes left",
        blocks.heap_bytes()
    );
    assert_eq!(blocks.omega.to_bits(), omega.to_bits());
}

#[test]
fn the_f32_values_released_and_rounded_again_are_the_same_bits() {
    let sys = small_system();
    let upper = SymmetricBlockCsr::new(&sys.a);
    let mut values = SymmetricValuesF32::default();
    values.set_kernel(SimdKernel::Portable);
    assert!(values.assign(&upper));
    // The values and the zero block past the last, exactly (no doubled capacity).
    let blocks = upper.block_count() + 1;
    let held = values.heap_bytes();
    assert!(held >= blocks * 36, "{held}");
    assert!(
        held < blocks * 36 + sys.a.n * 3 * 8 * 4,
        "{held} for {blocks} blocks"
    );
    let x = common::Rng::new(7).vector(sys.a.n * 3, 1.0);
    let mut first = vec![0.0; x.len()];
    values.spmv(&upper, &x, &mut first);
    values.release();
    assert_eq!(values.heap_bytes(), 0);
    assert!(!values.matches(&upper));
    assert!(values.assign(&upper));
    let mut again = vec![0.0; x.len()];
    values.spmv(&upper, &x, &mut again);
    assert_eq!(
        common::bits(&first),
        common::bits(&again),
        "the kernel is kept"
    );
}

#[test]
fn a_step_frees_the_unit_vectors_with_the_same_geometry() {
    let text = small_case().replace("operator = \"assembled\"", "operator = \"assembled-upper\"");
    let mut sim: Simulation<3> = common::build(&text, &[]);
    assert!(
        !sim.nbrs.stored_unit_vectors().is_empty(),
        "kept for the assembly"
    );
    sim.prepare_step().expect("a prepared step");
    assert!(
        sim.nbrs.stored_unit_vectors().is_empty(),
        "freed once A is assembled"
    );
    // A fresh search storing them: the same geometry, bit for bit.
    let kept = common::fresh_neighbors(&sim, true);
    let x = &sim.particles.x;
    let formed = &sim.nbrs;
    assert_eq!(formed.j, kept.j);
    assert_eq!(kept.stored_unit_vectors().len(), kept.r.len());
    for i in 0..x.len() {
        for e in formed.pressure_range(i).chain(formed.far_range(i)) {
            let (r0, e0) = formed.geometry(i, e, x);
            let (r1, e1) = kept.geometry(i, e, x);
            assert_eq!(r0.to_bits(), r1.to_bits(), "entry {e} of {i}");
            assert_eq!(
                e0.map(f64::to_bits),
                e1.map(f64::to_bits),
                "entry {e} of {i}"
            );
        }
    }
    // The step completes with them formed (pressure, dissipation read the geometry).
    sim.step().expect("a step");
}

#[test]
fn the_estimated_factors_match_the_built_ones() {
    let case = parse_case(&small_case(), "test", &[]).expect("the small case");
    let sys = small_system();
    let blocks = inclusion_blocks::build(&sys.a, &params(), None)
        .expect("SPD blocks")
        .expect("the small case has inclusions");
    let built: usize = (0..blocks.patch_count())
        .map(|p| blocks.factor(p).heap_bytes())
        .sum();
    let built_rows: usize = (0..blocks.patch_count())
        .map(|p| blocks.patch_rows(p).len())
        .sum();
    let estimate = mph::preflight::inclusion_factors(&case, 3, case.spacing);
    // The rows the estimate assumes per block, against the built blocks'.
    let rows_each = built_rows as f64 / blocks.patch_count() as f64;
    let from_rows = InclusionFactors::of_blocks(
        (0..blocks.patch_count()).map(|p| blocks.patch_rows(p).len() as f64),
        3,
    );
    eprintln!(
        "{} blocks of {rows_each:.0} rows: factors {built} B built, {:.0} estimated from the \
         case, {:.0} from the built blocks' rows",
        blocks.patch_count(),
        estimate.kept,
        from_rows.kept
    );
    // The fill model on the built blocks' rows: within the 25 % the estimate aims at.
    let ratio = from_rows.kept / built as f64;
    assert!(
        (0.75..=1.25).contains(&ratio),
        "fill model / built = {ratio}"
    );
    // From the case alone: the rows per inclusion particle are the shipped case's 2.544
    // (l = 0.04 and 0.02); this case's coarser spacing gives a thinner rim (~1.9), so the
    // estimate is above the built factors here, not below.
    let ratio = estimate.kept / built as f64;
    assert!(
        (1.0..=1.5).contains(&ratio),
        "case estimate / built = {ratio}"
    );
    // The transient: the largest block's f64 values while it is factored.
    assert!(estimate.largest_transient >= 2.0 * estimate.kept / blocks.patch_count() as f64);
    // A case without the contrast response has none.
    let off = parse_case(
        &small_case(),
        "test",
        &["multigrid.material_contrast=off".to_string()],
    )
    .expect("the small case");
    assert_eq!(
        mph::preflight::inclusion_factors(&off, 3, off.spacing),
        InclusionFactors::default()
    );
}
