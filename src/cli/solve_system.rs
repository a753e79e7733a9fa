//! `mph solve-system DIR`: solve a system written by `--dump-system` with any of our solvers,
//! so solver variants can be compared (or a failure diagnosed) without re-running a case.

use crate::error::{InputError, MphError};
use crate::io::mtx::{read_mtx_coordinate, read_mtx_vector};
use crate::linalg::block_csr::{Block, BlockCsr};
use crate::linalg::CgParams;
use crate::multigrid::MultigridOverrides;
use crate::solver::{multigrid_params, LinearSolver, Method, SolveReport};
use std::collections::BTreeMap;
use std::path::Path;

/// A dumped system, as read back.
pub struct DumpedSystem<const D: usize> {
    pub a: BlockCsr<D>,
    pub b: Vec<f64>,
    pub x0: Vec<f64>,
    pub cells: Vec<[u32; D]>,
    /// Position of each block row's particle (x, y, z of `rows.csv`), for affine coarse modes.
    pub positions: Vec<[f64; D]>,
}

fn bad(dir: &Path, file: &str, msg: impl std::fmt::Display) -> MphError {
    MphError::Input(InputError::new(
        dir.join(file).display().to_string(),
        None,
        msg.to_string(),
    ))
}

/// The dimension of a dump: the number of components per particle in `rows.csv`.
pub fn dump_dimension(dir: &Path) -> Result<usize, MphError> {
    let text =
        std::fs::read_to_string(dir.join("rows.csv")).map_err(|e| bad(dir, "rows.csv", e))?;
    let max_comp = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(2).and_then(|c| c.parse::<usize>().ok()))
        .max()
        .ok_or_else(|| bad(dir, "rows.csv", "no rows"))?;
    Ok(max_comp + 1)
}

pub fn read_dump<const D: usize>(dir: &Path) -> Result<DumpedSystem<D>, MphError> {
    let text =
        std::fs::read_to_string(dir.join("rows.csv")).map_err(|e| bad(dir, "rows.csv", e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let cell_cols = [col("cell_i"), col("cell_j"), col("cell_k")];
    let pos_cols = [col("x"), col("y"), col("z")];
    if pos_cols[..D].iter().any(Option::is_none) {
        return Err(bad(dir, "rows.csv", "no x/y/z columns"));
    }
    let mut positions = Vec::new();
    if cell_cols[..D].iter().any(Option::is_none) {
        return Err(bad(
            dir,
            "rows.csv",
            "no cell_i/cell_j/cell_k columns (dump from an older mph?)",
        ));
    }
    let mut cells = Vec::new();
    for (k, line) in lines.enumerate() {
        if k % D != 0 {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let mut c = [0u32; D];
        for (a, slot) in c.iter_mut().enumerate() {
            let idx = cell_cols[a].unwrap_or(0);
            *slot = f
                .get(idx)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| bad(dir, "rows.csv", format!("line {}: bad cell index", k + 2)))?;
        }
        cells.push(c);
        let mut x = [0.0; D];
        for (a, slot) in x.iter_mut().enumerate() {
            let idx = pos_cols[a].unwrap_or(0);
            *slot = f
                .get(idx)
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(dir, "rows.csv", format!("line {}: bad position", k + 2)))?;
        }
        positions.push(x);
    }
    let (n, m, entries) =
        read_mtx_coordinate(&dir.join("A.mtx")).map_err(|e| bad(dir, "A.mtx", e))?;
    if n != m || n != cells.len() * D {
        return Err(bad(
            dir,
            "A.mtx",
            format!("{n}×{m} does not match {} rows.csv rows", cells.len() * D),
        ));
    }
    let mut rows: Vec<BTreeMap<u32, Block<D>>> = vec![BTreeMap::new(); cells.len()];
    for (i, j, v) in entries {
        let blk = rows[i / D].entry((j / D) as u32).or_insert([[0.0; D]; D]);
        blk[i % D][j % D] += v;
    }
    let mut a = BlockCsr::<D> {
        n: cells.len(),
        ncols: cells.len(),
        ..Default::default()
    };
    a.row_ptr.push(0);
    for r in rows {
        for (c, blk) in r {
            a.col.push(c);
            a.val.push(blk);
        }
        a.row_ptr.push(a.col.len());
    }
    let b = read_mtx_vector(&dir.join("b.mtx")).map_err(|e| bad(dir, "b.mtx", e))?;
    let x0 = read_mtx_vector(&dir.join("x0.mtx")).map_err(|e| bad(dir, "x0.mtx", e))?;
    if b.len() != n || x0.len() != n {
        return Err(bad(dir, "b.mtx", "b or x0 length differs from A"));
    }
    Ok(DumpedSystem {
        a,
        b,
        x0,
        cells,
        positions,
    })
}

/// Solves the dumped system with each method; returns (method, report or error text).
pub fn solve_dump<const D: usize>(
    sys: &DumpedSystem<D>,
    methods: &[Method],
    params: CgParams,
    spec: &MultigridOverrides,
) -> Vec<(Method, Result<SolveReport, String>, Option<String>)> {
    methods
        .iter()
        .map(|&m| {
            let mut solver = LinearSolver::new(m, params, multigrid_params(m, spec));
            let mut x = sys.x0.clone();
            let ids: Vec<u32> = (0..sys.a.n as u32).collect();
            let r = solver
                .solve_at(
                    &sys.a,
                    &sys.cells,
                    Some(&sys.positions),
                    &ids,
                    &sys.b,
                    &mut x,
                )
                .map_err(|e| e.to_string());
            (m, r, solver.last_hierarchy.clone())
        })
        .collect()
}

// The command line of `mph solve-system`.

#[derive(clap::Args)]
pub struct Args {
    /// A `system_<step>` directory.
    dir: std::path::PathBuf,
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "cg,jacobi-cg,mgcg,sa-cheb-mgcg,patch-mgcg"
    )]
    solvers: Vec<String>,
    #[arg(long, default_value_t = 1e-6)]
    tolerance: f64,
    #[arg(long, default_value_t = 20000)]
    max_iterations: usize,
    /// Multigrid options as in a case's [multigrid] table, e.g. --mg chebyshev_degree=4.
    #[arg(long = "mg", value_name = "KEY=VALUE")]
    mg: Vec<String>,
    /// Print each hierarchy.
    #[arg(long)]
    verbose: bool,
}

pub fn main(args: Args) -> std::process::ExitCode {
    super::finish(solve_system_command(&args))
}

/// Parses `--mg` like a case's [multigrid] table, solves with each solver and prints a
/// CSV line per solver.
fn solve_system_command(args: &Args) -> Result<(), MphError> {
    let methods = Method::parse_list(&args.solvers)?;
    let mut table = toml::Table::new();
    for kv in &args.mg {
        let (k, v) = kv.split_once('=').ok_or_else(|| {
            MphError::Input(InputError::new("--mg", Some(kv), "expected KEY=VALUE"))
        })?;
        let value = format!("x = {v}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|t| t.get("x").cloned())
            .unwrap_or_else(|| toml::Value::String(v.to_string()));
        table.insert(k.to_string(), value);
    }
    let spec: MultigridOverrides = serde_path_to_error::deserialize(toml::Value::Table(table))
        .map_err(|e| {
            let key = e.path().to_string();
            let key = (key != ".").then_some(key);
            MphError::Input(InputError::new("--mg", key.as_deref(), e.inner().message()))
        })?;
    // The same checks as a case's [multigrid] table: a typo'd value is refused, not ignored.
    spec.validate("--mg", "")?;
    if spec.cycle_viscosity_radius_ratio.is_some() {
        return Err(MphError::Input(InputError::new(
            "--mg",
            Some("cycle_viscosity_radius_ratio"),
            "needs the matrix-free operator of a run (solver.operator = \"matrix-free\"); a \
             dumped system is an assembled A without its pair data",
        )));
    }
    // The split acts where a run computes the rows' cells from the positions; a dump holds
    // the cells its run aggregated by (sub-cells if the run split them).
    if spec.first_aggregate_split.is_some() {
        return Err(MphError::Input(InputError::new(
            "--mg",
            Some("first_aggregate_split"),
            "is applied by a run when it computes the rows' cells from the positions; a \
             dump's rows.csv holds the cells its run aggregated by (run the case with the key \
             and --dump-system to solve a system with sub-cell aggregates)",
        )));
    }
    let params = CgParams {
        tolerance: args.tolerance,
        max_iterations: args.max_iterations,
    };
    let dir = &args.dir;
    let results = match dump_dimension(dir)? {
        2 => solve_dump(&read_dump::<2>(dir)?, &methods, params, &spec),
        _ => solve_dump(&read_dump::<3>(dir)?, &methods, params, &spec),
    };
    println!("solver,iterations,rel_residual,setup_seconds,solve_seconds,fallback,levels");
    for (m, r, h) in results {
        match r {
            Ok(r) => {
                println!(
                    "{},{},{:.3e},{:.4},{:.4},{},{}",
                    m.name(),
                    r.iterations,
                    r.rel_residual,
                    r.setup_seconds,
                    r.solve_seconds,
                    r.fallback,
                    r.levels
                );
                if r.levels == 1 {
                    // One level is the coarsest: the "preconditioner" was an exact solve.
                    eprintln!(
                        "mph: note: {}: the whole system fits the coarsest level \
                         (multigrid.coarsest_size), so it was solved directly; its {} \
                         iteration(s) say nothing about the cycle (try --mg coarsest_size=4)",
                        m.name(),
                        r.iterations
                    );
                }
            }
            Err(e) => println!("{},failed: {e}", m.name()),
        }
        if args.verbose {
            if let Some(h) = h {
                println!("{h}");
            }
        }
    }
    Ok(())
}
