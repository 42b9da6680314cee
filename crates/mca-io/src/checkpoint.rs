//! Checkpoints: the whole state of a run in one file, `checkpoint.mca`,
//! written atomically (a temporary file, then a rename).
//!
//! Layout: the 16-byte magic `mca-checkpoint\n\0`, the format version
//! (u32, little-endian), the payload length (u64) and its FNV-1a 64-bit
//! checksum (u64), then the payload: bincode of the simulation (elements,
//! pairs with their plastic, incubation and breaking state, contacts, the
//! cell, drivers and loads, counters, energy accounts), the run loop's
//! progress (with what the bars of an SHPB test carried so far) and the
//! output writer's cursors. Version 2 added the SHPB record. The scratch of the step is
//! rebuilt on loading.

use mca_core::Simulation;
use mca_lab::Progress;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// File name of the checkpoint in a run directory.
pub const FILE: &str = "checkpoint.mca";
/// First bytes of every checkpoint.
pub const MAGIC: &[u8; 16] = b"mca-checkpoint\n\0";
/// The format this build writes and reads.
pub const VERSION: u32 = 2;

/// Where the output files stood at the checkpoint.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct WriterState {
    /// The history header is written.
    pub header_written: bool,
    /// Bytes of history.csv.
    pub history_len: u64,
    /// Bytes of cracks.csv, if it exists.
    pub cracks_len: Option<u64>,
    /// Frames written.
    pub pvd: Vec<crate::vtu::PvdEntry>,
    /// Pair frames written.
    pub pairs_pvd: Vec<crate::vtu::PvdEntry>,
}

/// A checkpoint, as read back.
#[derive(Deserialize)]
pub struct Checkpoint {
    /// The scenario as named when the run started.
    pub scenario: String,
    /// The simulation.
    pub sim: Simulation,
    /// The run loop's state.
    pub progress: Progress,
    /// The outputs' state.
    pub writer: WriterState,
}

#[derive(Serialize)]
struct CheckpointRef<'a> {
    scenario: &'a str,
    sim: &'a Simulation,
    progress: &'a Progress,
    writer: &'a WriterState,
}

/// Why a checkpoint cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Not there, or not readable.
    #[error("{path}: cannot be read: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a checkpoint at all.
    #[error("{path}: is not an mca checkpoint (it does not start with the checkpoint header)")]
    NotACheckpoint {
        /// The file.
        path: String,
    },
    /// Written by another format version.
    #[error("{path}: checkpoint format version {found}; this mca reads version {VERSION} only (resume it with the mca that wrote it, or start the run again)")]
    Version {
        /// The file.
        path: String,
        /// Its version.
        found: u32,
    },
    /// Truncated or altered.
    #[error("{path}: the checkpoint is damaged ({what}); start the run again or restore the file")]
    Damaged {
        /// The file.
        path: String,
        /// What is wrong.
        what: String,
    },
}

fn fnv1a(data: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in data {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Write a checkpoint into `dir` atomically.
pub fn write(
    dir: &Path,
    scenario: &str,
    sim: &Simulation,
    progress: &Progress,
    writer: &WriterState,
) -> std::io::Result<()> {
    sim.assert_stress_current();
    let payload = bincode::serialize(&CheckpointRef {
        scenario,
        sim,
        progress,
        writer,
    })
    .map_err(std::io::Error::other)?;
    let mut out = Vec::with_capacity(payload.len() + 36);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    crate::atomic::write_atomic(&dir.join(FILE), &out)
}

/// Read and check a checkpoint file.
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: name.clone(),
        source,
    })?;
    if bytes.len() < 16 || &bytes[..16] != MAGIC {
        return Err(CheckpointError::NotACheckpoint { path: name });
    }
    let damaged = |what: &str| CheckpointError::Damaged {
        path: name.clone(),
        what: what.to_string(),
    };
    if bytes.len() < 36 {
        return Err(damaged("truncated header"));
    }
    let version = u32::from_le_bytes(bytes[16..20].try_into().unwrap());
    if version != VERSION {
        return Err(CheckpointError::Version {
            path: name,
            found: version,
        });
    }
    let len = u64::from_le_bytes(bytes[20..28].try_into().unwrap());
    let sum = u64::from_le_bytes(bytes[28..36].try_into().unwrap());
    let payload = &bytes[36..];
    if payload.len() as u64 != len {
        return Err(damaged(&format!(
            "{} bytes of state where the header says {len}",
            payload.len()
        )));
    }
    if fnv1a(payload) != sum {
        return Err(damaged("checksum mismatch"));
    }
    let mut c: Checkpoint =
        bincode::deserialize(payload).map_err(|e| damaged(&format!("cannot decode: {e}")))?;
    c.sim.refresh();
    Ok(c)
}
