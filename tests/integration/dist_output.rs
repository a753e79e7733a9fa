//! The writers of a distributed run's output without MPI (docs/parallel.md "Output and
//! checkpoints"): `parallel::output` (VTU pieces, `.pvtu`, `.pvd`) and
//! `parallel::checkpoint_dist` (checkpoints in id order, gathered in rounds of ids), fed with
//! the particles of a real simulation split over pretend ranks, against the one-process
//! frame and the one-process checkpoint format.

use crate::common::{build, run_steps, temp_dir, DAM_BREAK_2D};
use mph::checkpoint::{self, particle_record_bytes, Checkpoint, RunState};
use mph::io::run_output::Frames;
use mph::io::vtk::{read_pvd, read_pvtu, read_vtu, write_pvtu, PointData, VtuData};
use mph::parallel::checkpoint_dist::{
    block_records, encode_in_id_order, order_block, record_id, sorted_by_id,
};
use mph::parallel::output::{piece_sources, pvtu_name, PieceFrames};
use mph::particles::Particles;
use mph::simulation::Simulation;
use std::collections::HashMap;

/// The particles of `p` at `indices` (every array the frame and the checkpoint read).
fn subset<const D: usize>(p: &Particles<D>, indices: &[usize]) -> Particles<D> {
    let mut s = Particles::<D>::default();
    for &i in indices {
        s.push(p.x[i], p.u[i], p.kind[i], p.material[i], p.motion[i]);
        *s.id.last_mut().unwrap() = p.id[i];
        *s.u_prev.last_mut().unwrap() = p.u_prev[i];
        *s.u_prev2.last_mut().unwrap() = p.u_prev2[i];
        *s.unwrap.last_mut().unwrap() = p.unwrap[i];
        *s.strain.last_mut().unwrap() = p.strain[i];
        *s.pressure.last_mut().unwrap() = p.pressure[i];
    }
    s
}

/// A 2D dam break two steps in: particles have moved, pressures and strains are non-zero.
fn moved() -> Simulation<2> {
    let mut sim = build::<2>(DAM_BREAK_2D, &["spacing=2e-3", "time_step=2e-3"]);
    run_steps(&mut sim, 2);
    sim
}

/// `size` pretend ranks: particle i goes to rank (i * 7 + i / 5) % (size - 1), so the last
/// rank owns nothing (a rank may well hold no particle) and every rank's particles are out
/// of id order.
fn split<const D: usize>(p: &Particles<D>, size: usize) -> Vec<Vec<usize>> {
    let mut ranks = vec![Vec::new(); size];
    for i in (0..p.len()).rev() {
        ranks[(i * 7 + i / 5) % (size - 1)].push(i);
    }
    ranks
}

fn by_id(v: &VtuData) -> HashMap<u64, Vec<u64>> {
    let (ids, _) = v.array("id").unwrap();
    let mut m = HashMap::new();
    for (i, &id) in ids.iter().enumerate() {
        let mut bits: Vec<u64> = v.points[i].iter().map(|x| x.to_bits()).collect();
        for (_, values, c) in &v.arrays {
            bits.extend(values[i * c..(i + 1) * c].iter().map(|x| x.to_bits()));
        }
        assert!(m.insert(id as u64, bits).is_none(), "id {id} twice");
    }
    m
}

#[test]
fn pieces_of_four_ranks_hold_the_one_process_frame_and_the_series_lists_them() {
    let sim = moved();
    let dir = temp_dir("dist-output", "pieces");
    let size = 4;
    let ranks = split(&sim.particles, size);
    assert!(ranks[size - 1].is_empty() && ranks[0].len() > 10);
    let mut writers: Vec<PieceFrames> = (0..size)
        .map(|r| PieceFrames::new(&dir.join("dist"), r, size).unwrap())
        .collect();
    let mut reference = Frames::new(&dir.join("one")).unwrap();
    reference.write(&sim).unwrap();
    for (r, w) in writers.iter().enumerate() {
        w.write_piece(sim.step, &subset(&sim.particles, &ranks[r]), false)
            .unwrap();
    }
    // Rank 0 writes the index; its own particles only declare the arrays.
    let mine = subset(&sim.particles, &ranks[0]);
    writers[0]
        .write_index(sim.step, sim.time(), &mine, false)
        .unwrap();

    let series = read_pvd(&dir.join("dist/particles.pvd")).unwrap();
    assert_eq!(series, vec![(sim.time(), pvtu_name(sim.step))]);
    let index = read_pvtu(&dir.join("dist").join(pvtu_name(sim.step))).unwrap();
    assert_eq!(index.pieces, piece_sources(sim.step, size));
    let one = read_vtu(&dir.join("one").join(&reference.list()[0].1)).unwrap();
    let declared: Vec<(String, usize)> = index
        .arrays
        .iter()
        .map(|(n, _, c)| (n.clone(), *c))
        .collect();
    let arrays: Vec<(String, usize)> = one.arrays.iter().map(|(n, _, c)| (n.clone(), *c)).collect();
    assert_eq!(declared, arrays);
    let types: Vec<&str> = index.arrays.iter().map(|(_, t, _)| t.as_str()).collect();
    assert_eq!(
        types,
        ["Float64", "Float64", "Float64", "Int32", "Int32", "Int32"]
    );

    let mut union = HashMap::new();
    for (r, piece) in index.pieces.iter().enumerate() {
        let v = read_vtu(&dir.join("dist/frames").join(piece)).unwrap();
        assert_eq!(v.points.len(), ranks[r].len(), "piece of rank {r}");
        for (id, bits) in by_id(&v) {
            assert!(union.insert(id, bits).is_none(), "id {id} in two pieces");
        }
    }
    assert_eq!(union, by_id(&one), "the pieces hold the frame, bit for bit");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_pvtu_without_pieces_or_with_a_repeated_array_is_refused_and_a_broken_one_is_not_read() {
    let dir = temp_dir("dist-output", "pvtu");
    std::fs::create_dir_all(&dir).unwrap();
    let v = [1.0];
    let path = dir.join("a.pvtu");
    let e = write_pvtu(&path, &[("p", PointData::Scalar(&v))], &[]).unwrap_err();
    assert!(e.to_string().contains("no piece"), "{e}");
    let e = write_pvtu(
        &path,
        &[("p", PointData::Scalar(&v)), ("p", PointData::Scalar(&v))],
        &["x.vtu".into()],
    )
    .unwrap_err();
    assert!(e.to_string().contains("repeated"), "{e}");
    assert!(!path.exists(), "nothing written");
    write_pvtu(&path, &[("p", PointData::Scalar(&v))], &["a&b.vtu".into()]).unwrap();
    let back = read_pvtu(&path).unwrap();
    assert_eq!(
        back.pieces,
        vec!["a&b.vtu".to_string()],
        "names are escaped"
    );
    // Cut short: an element left open is an error, not a shorter list.
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, &text[..text.find("</PUnstructuredGrid>").unwrap()]).unwrap();
    let e = read_pvtu(&path).unwrap_err();
    assert!(e.to_string().contains("not closed"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The run state a checkpoint stores (values that show up if misplaced).
fn run_state(sim: &Simulation<2>) -> RunState<2> {
    RunState {
        initial_energy: 1.25,
        total_iterations: 77,
        unconverged_steps: 1,
        next_frame: 0.5,
        frames: vec![(0.0, pvtu_name(0)), (sim.time(), pvtu_name(sim.step))],
        guard_box: ([-1.0, -2.0], [3.0, 4.0]),
    }
}

#[test]
fn a_checkpoint_gathered_in_rounds_from_three_ranks_is_the_id_ordered_one_process_file() {
    let sim = moved();
    let whole = Checkpoint::of(&sim, "case = 1", &run_state(&sim));
    // Independent reference: the existing encoder on the particles permuted into id order.
    let mut sorted = whole.clone();
    let order: Vec<u32> = sorted_by_id(&sorted.particles)
        .iter()
        .map(|&i| i as u32)
        .collect();
    sorted.particles.permute(&order);
    assert!(sorted.particles.id.windows(2).all(|w| w[0] < w[1]));
    let reference = checkpoint::encode(&sorted);
    assert!(encode_in_id_order(&whole) == reference);
    // Storage order is not id order two steps in... or the test would prove little.
    assert_ne!(
        checkpoint::encode(&whole),
        reference,
        "storage order = id order"
    );

    // What rank 0 does: the head, the rounds (each rank's records of the round, in rank
    // order, sorted by id), the CRC-32 of it all.
    let ranks = split(&sim.particles, 3);
    let parts: Vec<Particles<2>> = ranks.iter().map(|r| subset(&sim.particles, r)).collect();
    let n = sim.particles.len();
    let end = u64::from(*sim.particles.id.iter().max().unwrap()) + 1;
    for block in [1u64, 13, 97, end, 1 << 18] {
        let mut bytes = checkpoint::encode_head(&whole, n);
        for k in 0..end.div_ceil(block) {
            let mut gathered = Vec::new();
            for p in &parts {
                gathered.extend(block_records(
                    p,
                    &sorted_by_id(p),
                    k * block..(k + 1) * block,
                ));
            }
            bytes.extend(order_block(&gathered, 2).unwrap());
        }
        let sum = checkpoint::crc32(&bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        assert!(bytes == reference, "rounds of {block} ids");
    }

    // It reads and restores on one process like any checkpoint.
    let dir = temp_dir("dist-output", "ckpt");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("c.mphckpt");
    std::fs::write(&path, &reference).unwrap();
    let back: Checkpoint<2> = checkpoint::read(&path).unwrap();
    assert_eq!(back.run, run_state(&sim));
    assert_eq!(back.particles.id, sorted.particles.id);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_particle_two_ranks_claim_is_an_error_naming_its_id() {
    let sim = moved();
    let p = &sim.particles;
    let by_id = sorted_by_id(p);
    let mut gathered = block_records(p, &by_id, 0..40);
    assert_eq!(gathered.len(), 40 * particle_record_bytes(2));
    assert_eq!(record_id(&gathered[..particle_record_bytes(2)], 2), 0);
    gathered.extend(block_records(p, &by_id, 17..18));
    let e = order_block(&gathered, 2).unwrap_err();
    assert!(e.contains("particle id 17 is held by two ranks"), "{e}");
    let e = order_block(&gathered[1..], 2).unwrap_err();
    assert!(e.contains("not whole particle records"), "{e}");
}
