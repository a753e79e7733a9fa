//! Validation of a deserialised case: every value checked, errors naming file, key, problem.

use super::*;

impl Case {
    /// The wall thickness t = wall_layers · spacing (m) that coordinate strings refer to.
    pub fn wall_thickness(&self) -> f64 {
        f64::from(self.wall_layers) * self.spacing
    }

    /// The case's `name`, or else the stem of its file (`cases/dam_break_2d.toml` →
    /// `dam_break_2d`), or `case` if the path has none.
    pub fn display_name(&self, path: &Path) -> String {
        if let Some(name) = self.name.as_deref().filter(|n| !n.is_empty()) {
            return name.to_string();
        }
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "case".to_string())
    }

    /// The fully resolved case (defaults filled in, overrides applied) as TOML, for the
    /// output's `case.toml`; loading it gives back an equal case.
    ///
    /// Serialising these plain types cannot fail in practice; should it, the text is a TOML
    /// comment saying why, so writing `case.toml` never aborts a run.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self)
            .unwrap_or_else(|e| format!("# the case could not be written as TOML: {e}\n"))
    }

    /// Checks every value for physical and structural sense; `file` is what the error names.
    ///
    /// The first problem found is returned, with the dotted key (array entries by index, e.g.
    /// `block.1.min`) and a message saying what is wrong and what the value is.
    pub fn validate(&self, file: &str) -> Result<(), InputError> {
        let fail = |key: &str, message: String| InputError::new(file, Some(key), message);
        let dim = self.dimension;
        if dim != 2 && dim != 3 {
            return Err(fail("dimension", format!("must be 2 or 3, got {dim}")));
        }
        if let Some(name) = &self.name {
            // The name becomes the output directory `out/<name>`.
            if name.is_empty() || name == "." || name == ".." || name.contains(['/', '\\']) {
                return Err(fail(
                    "name",
                    format!("must be a non-empty name without path separators, got {name:?}"),
                ));
            }
        }
        positive(file, "spacing", self.spacing)?;
        positive(file, "time_step", self.time_step)?;
        positive(file, "end_time", self.end_time)?;
        non_negative(file, "output_interval", self.output_interval)?;
        finite_vector(file, "gravity", &self.gravity, dim)?;
        for (key, ratio) in [
            ("pressure_radius_ratio", self.pressure_radius_ratio),
            ("viscosity_radius_ratio", self.viscosity_radius_ratio),
        ] {
            if !(ratio.is_finite() && ratio >= 1.0) {
                return Err(fail(key, format!("must be finite and >= 1, got {ratio:?}")));
            }
        }
        let skin = self.verlet_skin_ratio;
        if !(skin.is_finite() && (0.0..=2.0).contains(&skin)) {
            return Err(fail(
                "verlet_skin_ratio",
                format!("must be finite and in [0, 2] (spacings), got {skin:?}"),
            ));
        }
        self.validate_solver(file)?;
        self.validate_guards(file)?;
        self.validate_multigrid(file)?;
        self.validate_materials(file)?;
        self.validate_surface_tension(file)?;
        self.validate_blocks(file)?;
        if let Some(domain) = &self.domain {
            let t = self.wall_thickness();
            let min = resolve_point(file, "domain.min", &domain.min, dim, t)?;
            let max = resolve_point(file, "domain.max", &domain.max, dim, t)?;
            ordered(file, "domain", &min, &max)?;
            if !domain.periodic.is_empty() && domain.periodic.len() != dim {
                return Err(fail(
                    "domain.periodic",
                    format!(
                        "must be empty or have {dim} entries (one per axis), got {}",
                        domain.periodic.len()
                    ),
                ));
            }
            self.validate_blocks_inside(file, &min, &max)?;
        }
        Ok(())
    }

    /// Every block must lie inside a declared `[domain]`: particles outside it would be
    /// wrapped (periodic axes) or stop the run at once (domain guard).
    fn validate_blocks_inside(&self, file: &str, lo: &[f64], hi: &[f64]) -> Result<(), InputError> {
        let t = self.wall_thickness();
        // Round-off slack: blocks are often written as "0.06+t" against a domain of the same.
        let slack = 1e-9 * self.spacing;
        for (i, b) in self.blocks.iter().enumerate() {
            if b.file.is_some() {
                // Particle lists have no box; the domain guard checks their particles.
                continue;
            }
            for (field, coords) in [("min", &b.min), ("max", &b.max)] {
                let key = format!("block.{i}.{field}");
                let p = resolve_point(file, &key, coords, self.dimension, t)?;
                if let Some(k) =
                    (0..p.len()).find(|&k| p[k] < lo[k] - slack || p[k] > hi[k] + slack)
                {
                    return Err(InputError::new(
                        file,
                        Some(&key),
                        format!(
                            "the block reaches outside the [domain] on axis {k}: {field} = {:?}, \
                             domain is {:?} to {:?}",
                            p[k], lo[k], hi[k]
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    fn validate_guards(&self, file: &str) -> Result<(), InputError> {
        let fail = |key: &str, message: String| InputError::new(file, Some(key), message);
        let g = &self.guards;
        positive(file, "guards.cfl_limit", g.cfl_limit)?;
        non_negative(file, "guards.wall_distance", g.wall_distance)?;
        if g.wall_distance >= 1.0 {
            return Err(fail(
                "guards.wall_distance",
                format!(
                    "must be below 1 (spacings; fluid rests about 1 spacing from walls), got {:?}",
                    g.wall_distance
                ),
            ));
        }
        non_negative(file, "guards.domain_margin", g.domain_margin)?;
        Ok(())
    }

    fn validate_multigrid(&self, file: &str) -> Result<(), InputError> {
        self.multigrid.validate(file, "multigrid.")?;
        // The matrix-free operator and the assembled A's upper triangle keep an f32 copy of
        // their values for the cycle; the streamed diagnostic does not.
        if self.multigrid.precision == Some(crate::linalg::Precision::F32)
            && self.solver.operator == crate::solver::OperatorMode::Streamed
        {
            return Err(InputError::new(
                file,
                Some("multigrid.precision"),
                "\"f32\" needs solver.operator = \"matrix-free\" or \"assembled\" (the \
                 streamed operator keeps no f32 copy of its data)"
                    .to_string(),
            ));
        }
        // Only the matrix-free operator keeps a second viscous operator for the cycle, and
        // its pairs must be within the lists' reach (h_v) and no shorter than C's (h_p).
        // h_c = h_v is A itself: accepted with any operator (so a case that sets the key can
        // still be switched to another operator).
        if let Some(r) = self.multigrid.cycle_viscosity_radius_ratio {
            let key = Some("multigrid.cycle_viscosity_radius_ratio");
            let (lo, hi) = (self.pressure_radius_ratio, self.viscosity_radius_ratio);
            if !(lo..=hi).contains(&r) {
                return Err(InputError::new(
                    file,
                    key,
                    format!(
                        "must be in [pressure_radius_ratio, viscosity_radius_ratio] = \
                         [{lo:?}, {hi:?}], got {r:?}"
                    ),
                ));
            }
            if r != hi && self.solver.operator != crate::solver::OperatorMode::MatrixFree {
                return Err(InputError::new(
                    file,
                    key,
                    format!(
                        "{r:?} needs solver.operator = \"matrix-free\" (the other operators \
                         have no separate operator for the multigrid cycle); set it to the \
                         viscosity_radius_ratio, {hi:?}, for the cycle to use A"
                    ),
                ));
            }
        }
        if let Some(crate::multigrid::AggregateSplit::Axes(v)) =
            &self.multigrid.first_aggregate_split
        {
            if v.len() != self.dimension {
                return Err(InputError::new(
                    file,
                    Some("multigrid.first_aggregate_split"),
                    format!(
                        "has {} values for a {}D case: give one per axis or a single number",
                        v.len(),
                        self.dimension
                    ),
                ));
            }
        }
        // A streamed operator hands the multigrid no fine matrix.
        if !self.solver.operator.is_assembled() {
            let params = crate::solver::multigrid_params(self.solver.method, &self.multigrid);
            if let Some(Err(why)) = params.map(|p| p.fine_matrix_free()) {
                return Err(InputError::new(
                    file,
                    Some("solver.operator"),
                    format!(
                        "\"{}\" with method \"{}\": {why}",
                        crate::case::variant_names::<crate::solver::OperatorMode>()
                            [self.solver.operator as usize],
                        self.solver.method.name()
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_solver(&self, file: &str) -> Result<(), InputError> {
        let fail = |key: &str, message: String| InputError::new(file, Some(key), message);
        let s = &self.solver;
        if !(s.tolerance.is_finite() && s.tolerance > 0.0 && s.tolerance < 1.0) {
            return Err(fail(
                "solver.tolerance",
                format!("must be finite and in (0, 1), got {:?}", s.tolerance),
            ));
        }
        if s.max_iterations < 1 {
            return Err(fail(
                "solver.max_iterations",
                format!("must be at least 1, got {}", s.max_iterations),
            ));
        }
        Ok(())
    }

    fn validate_materials(&self, file: &str) -> Result<(), InputError> {
        if self.materials.is_empty() {
            return Err(InputError::new(
                file,
                Some("material"),
                "at least one [[material]] is needed",
            ));
        }
        for (i, m) in self.materials.iter().enumerate() {
            if let Some(j) = self.materials[..i].iter().position(|o| o.name == m.name) {
                return Err(InputError::new(
                    file,
                    Some(&format!("material.{i}.name")),
                    format!("duplicate material name {:?} (also material.{j})", m.name),
                ));
            }
            positive(file, &format!("material.{i}.density"), m.density)?;
            validate_viscosity(file, i, m)?;
            for (field, value) in [
                ("bulk_viscosity", m.bulk_viscosity),
                ("bulk_modulus", m.bulk_modulus),
            ] {
                non_negative(file, &format!("material.{i}.{field}"), value)?;
            }
        }
        Ok(())
    }

    fn validate_surface_tension(&self, file: &str) -> Result<(), InputError> {
        let fail = |key: &str, message: String| InputError::new(file, Some(key), message);
        for (i, m) in self.materials.iter().enumerate() {
            non_negative(
                file,
                &format!("material.{i}.surface_tension"),
                m.surface_tension,
            )?;
        }
        let ratio = self.attraction_radius_ratio;
        if !(ratio.is_finite() && ratio >= 1.0) {
            return Err(fail(
                "attraction_radius_ratio",
                format!("must be finite and >= 1, got {ratio:?}"),
            ));
        }
        for (w, spec) in self.wetting.iter().enumerate() {
            let key = |k: &str| format!("wetting.{w}.{k}");
            if spec.materials.len() != 2 {
                return Err(fail(
                    &key("materials"),
                    format!(
                        "must name two materials, got {} ({:?})",
                        spec.materials.len(),
                        spec.materials
                    ),
                ));
            }
            for name in &spec.materials {
                if !self.materials.iter().any(|m| &m.name == name) {
                    return Err(fail(
                        &key("materials"),
                        format!("no material named {name:?}"),
                    ));
                }
            }
            if spec.materials[0] == spec.materials[1] {
                return Err(fail(
                    &key("materials"),
                    format!(
                        "names {:?} twice: a material's ratio with itself is 1",
                        spec.materials[0]
                    ),
                ));
            }
            let same = |o: &WettingSpec| {
                let (a, b) = (&spec.materials, &o.materials);
                a.len() == 2
                    && b.len() == 2
                    && ((a[0] == b[0] && a[1] == b[1]) || (a[0] == b[1] && a[1] == b[0]))
            };
            if let Some(j) = self.wetting[..w].iter().position(same) {
                return Err(fail(
                    &key("materials"),
                    format!("the pair {:?} is also wetting.{j}", spec.materials),
                ));
            }
            match (spec.ratio, spec.contact_angle) {
                (Some(_), Some(_)) => {
                    return Err(fail(
                        &key("contact_angle"),
                        "give either ratio or contact_angle, not both".into(),
                    ))
                }
                (None, None) => {
                    return Err(fail(
                        &key("ratio"),
                        "missing: give ratio (in [0, 1]) or contact_angle (degrees)".into(),
                    ))
                }
                (Some(r), None) if !(r.is_finite() && (0.0..=1.0).contains(&r)) => {
                    return Err(fail(&key("ratio"), format!("must be in [0, 1], got {r:?}")))
                }
                (None, Some(a)) if !(a.is_finite() && (0.0..=180.0).contains(&a)) => {
                    return Err(fail(
                        &key("contact_angle"),
                        format!("must be in [0, 180] degrees, got {a:?}"),
                    ))
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The wetting ratio of materials `a` and `b` (indices): 1 unless `[[wetting]]` lists
    /// the pair.
    pub fn wetting_ratio(&self, a: usize, b: usize) -> f64 {
        let (na, nb) = (&self.materials[a].name, &self.materials[b].name);
        self.wetting
            .iter()
            .find(|w| {
                w.materials.len() == 2
                    && ((&w.materials[0] == na && &w.materials[1] == nb)
                        || (&w.materials[0] == nb && &w.materials[1] == na))
            })
            .map_or(1.0, WettingSpec::ratio)
    }

    fn validate_blocks(&self, file: &str) -> Result<(), InputError> {
        let fail = |key: String, message: String| InputError::new(file, Some(&key), message);
        if self.blocks.is_empty() {
            return Err(InputError::new(
                file,
                Some("block"),
                "at least one [[block]] is needed",
            ));
        }
        let dim = self.dimension;
        let t = self.wall_thickness();
        for (i, b) in self.blocks.iter().enumerate() {
            let key = |field: &str| format!("block.{i}.{field}");
            if !self.materials.iter().any(|m| m.name == b.material) {
                let known: Vec<&str> = self.materials.iter().map(|m| m.name.as_str()).collect();
                return Err(fail(
                    key("material"),
                    format!(
                        "no [[material]] is named {:?} (known: {})",
                        b.material,
                        known.join(", ")
                    ),
                ));
            }
            match (&b.file, b.min.is_empty() && b.max.is_empty()) {
                (Some(_), false) => {
                    return Err(fail(
                        key("file"),
                        "give either `file` or `min`/`max`, not both".into(),
                    ))
                }
                (Some(_), true) => {
                    if b.kind == BlockKind::Fluid && b.velocity.is_some() {
                        return Err(fail(
                            key("velocity"),
                            "a fluid block read from `file` takes its velocities from the file"
                                .into(),
                        ));
                    }
                }
                (None, _) => {
                    let min = resolve_point(file, &key("min"), &b.min, dim, t)?;
                    let max = resolve_point(file, &key("max"), &b.max, dim, t)?;
                    ordered(file, &format!("block.{i}"), &min, &max)?;
                }
            }
            if let Some(v) = &b.velocity {
                finite_vector(file, &key("velocity"), v, dim)?;
            }
            if b.kind != BlockKind::Wall {
                for (field, given) in [
                    ("angular_velocity", b.angular_velocity.is_some()),
                    ("center", b.center.is_some()),
                ] {
                    if given {
                        return Err(fail(
                            key(field),
                            format!(
                                "is only allowed on blocks of kind \"wall\", this one is {:?}",
                                b.kind
                            ),
                        ));
                    }
                }
            }
            if let Some(w) = &b.angular_velocity {
                let n = if dim == 2 { 1 } else { 3 };
                finite_vector(file, &key("angular_velocity"), w, n)?;
            }
            if let Some(c) = &b.center {
                resolve_point(file, &key("center"), c, dim, t)?;
            }
        }
        if !self.blocks.iter().any(|b| b.kind == BlockKind::Fluid) {
            return Err(InputError::new(
                file,
                Some("block"),
                "no block of kind \"fluid\": there is nothing to simulate",
            ));
        }
        Ok(())
    }
}

/// A material's viscosity: `shear_viscosity` (Newtonian) or a `viscosity` model, not both;
/// the model's parameters within their physical ranges.
fn validate_viscosity(file: &str, i: usize, m: &MaterialSpec) -> Result<(), InputError> {
    let key = |k: &str| format!("material.{i}.{k}");
    match (&m.shear_viscosity, &m.viscosity) {
        (Some(_), Some(_)) => Err(InputError::new(
            file,
            Some(&key("viscosity")),
            "give either shear_viscosity (Newtonian) or a viscosity model, not both",
        )),
        (None, None) => Err(InputError::new(
            file,
            Some(&key("shear_viscosity")),
            "missing: give shear_viscosity (Pa·s) or a viscosity model table",
        )),
        (Some(mu), None) => non_negative(file, &key("shear_viscosity"), *mu),
        (
            None,
            Some(ViscositySpec::HerschelBulkley {
                consistency,
                flow_index,
                yield_stress,
                friction_angle,
                regularisation,
            }),
        ) => {
            let key = |k: &str| format!("material.{i}.viscosity.{k}");
            non_negative(file, &key("consistency"), *consistency)?;
            positive(file, &key("flow_index"), *flow_index)?;
            non_negative(file, &key("yield_stress"), *yield_stress)?;
            non_negative(file, &key("regularisation"), *regularisation)?;
            let phi = *friction_angle;
            if !(phi.is_finite() && (0.0..90.0).contains(&phi)) {
                return Err(InputError::new(
                    file,
                    Some(&key("friction_angle")),
                    format!("must be in [0, 90) degrees, got {phi:?}"),
                ));
            }
            if (*yield_stress > 0.0 || phi > 0.0) && *regularisation <= 0.0 {
                return Err(InputError::new(
                    file,
                    Some(&key("regularisation")),
                    format!(
                        "must be > 0 with a yield stress (yield_stress = {yield_stress}, \
                         friction_angle = {phi}): the unregularised law has an infinite \
                         viscosity in the plug; got {regularisation:?}"
                    ),
                ));
            }
            if *consistency == 0.0 && *yield_stress == 0.0 && phi == 0.0 {
                return Err(InputError::new(
                    file,
                    Some(&key("consistency")),
                    "is 0 with no yield stress: the material would have no viscosity",
                ));
            }
            Ok(())
        }
    }
}

/// `value` must be finite and > 0.
fn positive(file: &str, key: &str, value: f64) -> Result<(), InputError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(InputError::new(
            file,
            Some(key),
            format!("must be finite and > 0, got {value:?}"),
        ))
    }
}

/// `value` must be finite and ≥ 0.
fn non_negative(file: &str, key: &str, value: f64) -> Result<(), InputError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(InputError::new(
            file,
            Some(key),
            format!("must be finite and >= 0, got {value:?}"),
        ))
    }
}

/// `values` must have exactly `len` finite entries.
fn finite_vector(file: &str, key: &str, values: &[f64], len: usize) -> Result<(), InputError> {
    if values.len() != len {
        return Err(InputError::new(
            file,
            Some(key),
            format!("must have {len} entries, got {} ({values:?})", values.len()),
        ));
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(InputError::new(
            file,
            Some(key),
            format!("entry {k} must be finite, got {:?}", values[k]),
        )),
        None => Ok(()),
    }
}

/// Resolves a point of `dim` coordinates, which must all be finite.
fn resolve_point(
    file: &str,
    key: &str,
    coords: &[Coord],
    dim: usize,
    t: f64,
) -> Result<Vec<f64>, InputError> {
    let fail = |message: String| InputError::new(file, Some(key), message);
    if coords.len() != dim {
        return Err(fail(format!(
            "must have {dim} entries (dimension = {dim}), got {}",
            coords.len()
        )));
    }
    let point = resolve_coords(coords, t).map_err(fail)?;
    match point.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(fail(format!(
            "entry {k} must be finite, got {:?} (from {:?})",
            point[k], coords[k]
        ))),
        None => Ok(point),
    }
}

/// A box `prefix` must have min < max on every axis; the error names `prefix.min`.
fn ordered(file: &str, prefix: &str, min: &[f64], max: &[f64]) -> Result<(), InputError> {
    match min.iter().zip(max).position(|(lo, hi)| lo >= hi) {
        Some(axis) => Err(InputError::new(
            file,
            Some(&format!("{prefix}.min")),
            format!(
                "min must be < max on every axis, but on axis {axis} min = {:?} and max = {:?}",
                min[axis], max[axis]
            ),
        )),
        None => Ok(()),
    }
}
