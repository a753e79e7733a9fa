//! `solver.operator = "assembled-upper"` (docs/solver.md, "Material contrast in 3D: A kept as
//! its upper triangle only"): A assembled straight into its upper block triangle
//! (`physics::assembly::assemble_upper`) and its full rows read off the triangle
//! (`linalg::sym_rows::SymmetricRows`) by the multigrid build, so the full block CSR never
//! exists. Checked on the small 3D inclusions case of `rigid_deflation` and on the 2D dam
//! break: the view's rows are A's (upper blocks bit for bit, lower ones to round-off), the
//! sink's triangle is the bits of the upper copy of the assembled A, a short run keeps the
//! iterations (±1) and the hierarchy's decisions of the assembled mode, and the operator holds
//! the full A's bytes less.

use super::rigid_deflation::small_case;
use crate::common::{self, DAM_BREAK_2D};

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::sym_csr::SymmetricBlockCsr;
use mph::linalg::sym_rows::to_block_csr;
use mph::linalg::{BlockRows, LowerIndex, SymmetricRows};
use mph::physics::assembly::assemble_upper;
use mph::physics::Assembly;
use mph::simulation::Simulation;
use mph::solver::OperatorMode;

/// The small 3D inclusions case with `solver.operator = mode`.
fn small_case_with(mode: &str) -> String {
    let case = small_case();
    assert!(case.contains("operator = \"assembled\""));
    case.replace(
        "operator = \"assembled\"",
        &format!("operator = \"{mode}\""),
    )
}

/// The 2D dam break (l = 1e-3), two steps in with the next step prepared.
fn dam_break_2d_prepared() -> Simulation<2> {
    let mut sim = common::build::<2>(DAM_BREAK_2D, &[]);
    common::run_steps(&mut sim, 2);
    sim.prepare_step().expect("a prepared step");
    sim
}

/// The small 3D inclusions case two steps in (assembled mode), the next step prepared.
fn inclusions_3d_prepared() -> Simulation<3> {
    let mut sim = common::build::<3>(&small_case(), &[]);
    assert_eq!(sim.solver.operator, OperatorMode::Assembled);
    common::run_steps(&mut sim, 2);
    sim.prepare_step().expect("a prepared step");
    sim
}

/// The view's rows against the full A: the same pattern, upper blocks (j ≥ i) the same bits,
/// lower blocks A_ij = A_jiᵀ equal to A's own to round-off; the same diagonal blocks, block
/// count and products.
fn check_rows<const D: usize>(a: &BlockCsr<D>) {
    assert!(a.n > 100, "a real system");
    let upper = SymmetricBlockCsr::new(a);
    let mut lower = LowerIndex::default();
    lower.assign(&upper);
    let view = SymmetricRows::new(&upper, &lower);
    assert_eq!(view.rows(), a.n);
    assert_eq!(view.full_block_count(), a.block_count());
    let rows = to_block_csr(&view);
    assert_eq!(rows.row_ptr, a.row_ptr, "the same pattern");
    assert_eq!(rows.col, a.col, "the same columns, increasing");
    let largest = a
        .val
        .iter()
        .flatten()
        .flatten()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let mut worst: f64 = 0.0;
    let mut lower_blocks = 0;
    for i in 0..a.n {
        for k in a.row_ptr[i]..a.row_ptr[i + 1] {
            let (full, seen) = (&a.val[k], &rows.val[k]);
            if a.col[k] as usize >= i {
                for r in 0..D {
                    for c in 0..D {
                        assert_eq!(full[r][c].to_bits(), seen[r][c].to_bits(), "upper bits");
                    }
                }
            } else {
                lower_blocks += 1;
                for r in 0..D {
                    for c in 0..D {
                        worst = worst.max((full[r][c] - seen[r][c]).abs());
                    }
                }
            }
        }
        let d = view.diagonal_block(i).expect("a diagonal block");
        assert_eq!(d, &a.val[a.find(i, i).expect("diagonal")]);
    }
    assert!(lower_blocks > a.n, "the rows have lower blocks");
    assert!(
        worst <= 1e-11 * largest,
        "lower blocks {worst:e} off ({largest:e})"
    );
    // The same products as the triangle's (the view multiplies with it).
    let x = common::Rng::new(7).vector(a.n * D, 1.0);
    let mut y = vec![0.0; a.n * D];
    view.product(&x, &mut y);
    assert_eq!(common::bits(&y), common::bits(&common::product(&upper, &x)));
    // Through the generic consumers: the scalar diagonal is the full A's bit for bit.
    let (mut d_view, mut d_full) = (Vec::new(), Vec::new());
    view.scalar_diagonal(&mut d_view);
    a.diagonal(&mut d_full);
    assert_eq!(common::bits(&d_view), common::bits(&d_full));
}

#[test]
fn the_view_reads_the_full_rows_of_a_in_3d_and_2d() {
    let mut sim = inclusions_3d_prepared();
    sim.ensure_matrix();
    check_rows(sim.system().0);
    let mut sim = dam_break_2d_prepared();
    sim.ensure_matrix();
    check_rows(sim.system().0);
}

/// The sink's triangle, b and known pressures against the full assembly's.
fn check_sink<const D: usize>(sim: &Simulation<D>) {
    let full = common::reassemble(sim);
    let mut out = Assembly::default();
    let mut upper = SymmetricBlockCsr::default();
    assemble_upper(&sim.state(), &sim.fluid, &mut out, &mut upper);
    let copy = SymmetricBlockCsr::new(&full.matrix);
    assert_eq!(upper.rows(), copy.rows());
    assert_eq!(upper.row_ptr(), copy.row_ptr());
    assert_eq!(upper.col(), copy.col());
    assert_eq!(upper.chunk_rows(), copy.chunk_rows());
    assert_eq!(upper.window_rows(), copy.window_rows());
    let bits = |v: &[[[f64; D]; D]]| -> Vec<u64> {
        v.iter().flatten().flatten().map(|x| x.to_bits()).collect()
    };
    assert_eq!(bits(upper.val()), bits(copy.val()), "the upper copy's bits");
    assert_eq!(common::bits(&out.rhs), common::bits(&full.rhs), "b's bits");
    assert_eq!(
        common::bits(&out.known_pressure),
        common::bits(&full.known_pressure)
    );
    assert_eq!(out.matrix.block_count(), 0, "no full A");
    // Reassembling into the same storage gives the same triangle again.
    assemble_upper(&sim.state(), &sim.fluid, &mut out, &mut upper);
    assert_eq!(bits(upper.val()), bits(copy.val()));
}

#[test]
fn the_upper_sink_writes_the_bits_of_the_upper_copy() {
    check_sink(&inclusions_3d_prepared());
    check_sink(&dam_break_2d_prepared());
}

/// Per step: CG iterations, whether the hierarchy was built, what a refresh did with the
/// inclusions' factors, and the solve fell back.
fn run(mode: &str, steps: usize) -> Vec<(usize, bool, Option<bool>, bool)> {
    let mut sim = common::build::<3>(&small_case_with(mode), &[]);
    (0..steps)
        .map(|_| {
            let r = sim
                .step()
                .unwrap_or_else(|e| panic!("{mode}: step failed: {e:?}"));
            (
                r.solve.iterations,
                r.solve.rebuilt,
                sim.solver.kept_inclusion_factors(),
                r.solve.fallback,
            )
        })
        .collect()
}

/// A whole short run of the small inclusions case: the upper-only path takes the assembled
/// path's iterations within ±1 each step, builds and reuses the hierarchy at the same steps,
/// and keeps or refactors the inclusions' factors at the same steps.
#[test]
fn a_short_run_keeps_the_iterations_and_decisions_of_the_assembled_path() {
    let steps = 6;
    let full = run("assembled", steps);
    let upper = run("assembled-upper", steps);
    assert!(
        full.iter().any(|s| s.2.is_some()),
        "the run refreshes a kept hierarchy with inclusions' blocks: {full:?}"
    );
    for (k, (f, u)) in full.iter().zip(&upper).enumerate() {
        assert!(
            f.0.abs_diff(u.0) <= 1,
            "step {}: {} iterations against {} ({full:?} / {upper:?})",
            k + 1,
            u.0,
            f.0
        );
        assert_eq!((f.1, f.2, f.3), (u.1, u.2, u.3), "step {}", k + 1);
        assert!(!u.3, "no fallback");
    }
}

/// The operator of the upper-only path holds the full A's bytes less than the assembled
/// path's, but for the index of the lower blocks (at most an eighth of A's bytes in 3D).
#[test]
fn the_operator_holds_the_full_a_less() {
    let mut full = common::build::<3>(&small_case(), &[]);
    let mut upper = common::build::<3>(&small_case_with("assembled-upper"), &[]);
    common::run_steps(&mut full, 1);
    common::run_steps(&mut upper, 1);
    let a = &full.assembly.matrix;
    assert!(a.block_count() > 0);
    assert_eq!(upper.matrix_blocks(), Some(a.block_count()));
    assert_eq!(full.matrix_blocks(), Some(a.block_count()));
    let mut lower = LowerIndex::default();
    lower.assign(&SymmetricBlockCsr::new(a));
    let (a_bytes, lower_bytes) = (a.heap_bytes(), lower.heap_bytes());
    assert!(8 * lower_bytes <= a_bytes, "{lower_bytes} of {a_bytes}");
    let op = |s: &Simulation<3>| mph::memory::measure(s).operator as usize;
    let (op_full, op_upper) = (op(&full), op(&upper));
    assert!(
        op_upper + a_bytes <= op_full + lower_bytes,
        "operator {op_upper} B against {op_full} B, A {a_bytes} B, index {lower_bytes} B"
    );
}

// A block CSR read by rows need not be square: the ranks' owned rows of A have the local
// set's columns (owned and ghost), and their smoothed prolongator multiplies them by P₀ of
// all local rows. `multiply_rows` must check A's columns, not its rows, against B's rows,
// and give `multiply`'s product bit for bit.
#[test]
fn a_rectangular_block_csr_multiplies_by_rows_as_by_multiply() {
    use mph::linalg::block_ops::{multiply, multiply_rows};
    let block = |s: f64| -> [[f64; 2]; 2] { [[s, 0.5 * s], [-0.25 * s, 2.0 * s]] };
    // 2 rows × 3 columns, then B: 3 rows × 2 columns.
    let a = BlockCsr::<2> {
        n: 2,
        ncols: 3,
        row_ptr: vec![0, 2, 4],
        col: vec![0, 2, 1, 2],
        val: vec![block(1.0), block(2.0), block(-3.0), block(0.5)],
    };
    let b = BlockCsr::<2> {
        n: 3,
        ncols: 2,
        row_ptr: vec![0, 1, 2, 4],
        col: vec![0, 1, 0, 1],
        val: vec![block(1.5), block(-1.0), block(0.25), block(4.0)],
    };
    assert_eq!(BlockRows::<2>::cols(&a), 3);
    let by_rows = multiply_rows(&a, &b);
    let plain = multiply(&a, &b);
    assert_eq!((by_rows.n, by_rows.ncols), (2, 2));
    assert_eq!(by_rows.row_ptr, plain.row_ptr);
    assert_eq!(by_rows.col, plain.col);
    assert_eq!(by_rows.val, plain.val);
    // Row 0 = A₀₀B₀ + A₀₂B₂ has both columns; row 1 = A₁₁B₁ + A₁₂B₂ too.
    assert_eq!(by_rows.col, vec![0, 1, 0, 1]);
}
