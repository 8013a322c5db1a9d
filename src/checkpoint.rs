//! Checkpoints inside a job: everything the rest of a run depends on, so that a resumed job
//! continues bit for bit where it stopped.
//!
//! A component saves and restores itself with one walk over its fields ([`Persist`]): the
//! same code visits each field in the same order whether it is saving or loading, so the two
//! directions cannot drift apart. Networks travel as burn records (which keep their parameter
//! ids, the keys of the optimizer states), everything else through serde in postcard.
//!
//! A checkpoint file is `MAGIC`, the format version, the job key and env step, the body, and
//! the BLAKE3 hash of all that: a torn or foreign file is refused before anything is restored.

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fs::File;
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Bump when what a component saves changes: older checkpoints are then refused (their jobs
/// start over) instead of being misread.
///
/// Format 4: the single-actor methods save their actor half as one `TrainedActor`.
/// Format 5: each exploration process saves the noise it applied since the last evaluation.
/// Format 6: `td3` is an agent of its own, no longer SAVO's with K = 1.
/// Format 7: each optimizer saves its gradient-norm log (SAVO's summarizers keep one) and the
/// selection its sum of Q1(s, a_0).
pub const FORMAT_VERSION: u32 = 8;
const MAGIC: &[u8; 8] = b"SAVOCKPT";
const HASH_LEN: usize = 32;

#[derive(Debug, Error)]
pub enum CheckpointError {
    #[error("checkpoint file {path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("checkpoint encoding: {0}")]
    Encoding(#[from] postcard::Error),
    #[error("network state: {0}")]
    Record(String),
    /// The file is not a whole checkpoint of this format, or not of this job.
    #[error("{0}")]
    Invalid(String),
}

/// State that can be saved into a checkpoint and restored from one.
pub trait Persist {
    /// Visits every field the rest of a run depends on, in a fixed order, saving or restoring
    /// it as `snapshot` says.
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError>;
}

/// One component's state as a sequence of parts, written by a saving walk and read back, in
/// the same order, by a restoring one.
pub struct Snapshot {
    mode: Mode,
}

enum Mode {
    Save(Vec<Vec<u8>>),
    /// The parts left to read, and the device restored tensors go to.
    Load(std::vec::IntoIter<Vec<u8>>, Device),
}

impl Snapshot {
    /// Saves `component` into its parts.
    pub fn save(component: &mut dyn Persist) -> Result<Vec<Vec<u8>>, CheckpointError> {
        let mut snapshot = Self {
            mode: Mode::Save(Vec::new()),
        };
        component.persist(&mut snapshot)?;
        match snapshot.mode {
            Mode::Save(parts) => Ok(parts),
            Mode::Load(..) => unreachable!("a saving snapshot"),
        }
    }

    /// Restores `component` from `parts`, all of which it must read; tensors kept outside
    /// networks (last losses) go to `device`.
    pub fn restore(
        component: &mut dyn Persist,
        parts: Vec<Vec<u8>>,
        device: &Device,
    ) -> Result<(), CheckpointError> {
        let mut snapshot = Self {
            mode: Mode::Load(parts.into_iter(), device.clone()),
        };
        component.persist(&mut snapshot)?;
        match snapshot.mode {
            Mode::Load(rest, _) if rest.as_slice().is_empty() => Ok(()),
            _ => Err(CheckpointError::Invalid(
                "the checkpoint holds more state than this job restores".into(),
            )),
        }
    }

    /// Saves or restores one part of `target`: `save` encodes it, `load` decodes into it.
    pub fn part<T: ?Sized>(
        &mut self,
        target: &mut T,
        save: impl FnOnce(&T) -> Result<Vec<u8>, CheckpointError>,
        load: impl FnOnce(&mut T, Vec<u8>) -> Result<(), CheckpointError>,
    ) -> Result<(), CheckpointError> {
        match &mut self.mode {
            Mode::Save(parts) => {
                parts.push(save(target)?);
                Ok(())
            }
            Mode::Load(parts, _) => {
                let bytes = parts.next().ok_or_else(|| {
                    CheckpointError::Invalid("the checkpoint ends before this job's state".into())
                })?;
                load(target, bytes)
            }
        }
    }

    /// A plain value (counters, generators, env states).
    pub fn value<T: Serialize + DeserializeOwned>(
        &mut self,
        value: &mut T,
    ) -> Result<(), CheckpointError> {
        self.part(
            value,
            |v| Ok(postcard::to_stdvec(v)?),
            |v, bytes| {
                *v = postcard::from_bytes(&bytes)?;
                Ok(())
            },
        )
    }

    /// A network: its parameters with their ids.
    pub fn module<M: Module>(&mut self, module: &mut M) -> Result<(), CheckpointError> {
        self.part(
            module,
            |m| {
                Ok(m.clone()
                    .into_record()
                    .into_bytes()
                    .map_err(record)?
                    .to_vec())
            },
            |m, bytes| {
                let saved =
                    ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(record)?;
                *m = m.clone().try_load_record(saved).map_err(record)?;
                Ok(())
            },
        )
    }

    /// A tensor kept beside the networks for diagnostics (a last loss).
    pub fn tensor(&mut self, tensor: &mut Option<Tensor<1>>) -> Result<(), CheckpointError> {
        let mut value: Option<Vec<f32>> = tensor.clone().map(|t| {
            t.into_data()
                .try_into_vec::<f32>()
                .expect("float tensors hold f32")
        });
        self.value(&mut value)?;
        if let Mode::Load(_, device) = &self.mode {
            *tensor = value.map(|v| {
                let n = v.len();
                Tensor::from_data(TensorData::new(v, [n]), device)
            });
        }
        Ok(())
    }
}

/// A burn record error as a checkpoint error.
fn record(e: burn::store::RecordError) -> CheckpointError {
    CheckpointError::Record(e.to_string())
}

impl<T: Persist> Persist for Vec<T> {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.iter_mut().try_for_each(|item| item.persist(snapshot))
    }
}

impl<T: Persist> Persist for Option<T> {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.as_mut().map_or(Ok(()), |item| item.persist(snapshot))
    }
}

/// A job's checkpoint as read back: whose it is, at which env step, and its verified body.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub key: String,
    pub step: u64,
    pub body: Vec<u8>,
}

impl Checkpoint {
    /// Reads and verifies the checkpoint at `path`; `Ok(None)` where there is none.
    pub fn read(path: &Path) -> Result<Option<Self>, CheckpointError> {
        match std::fs::read(path) {
            Ok(bytes) => Self::from_bytes(&bytes).map(Some),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(CheckpointError::Io {
                path: path.to_path_buf(),
                source,
            }),
        }
    }

    /// The env step of job `key`'s checkpoint at `path` (`None` where there is none), or why the
    /// file there cannot serve (the job's claimant removes it and starts over).
    pub fn step_of(path: &Path, key: &str) -> Result<Option<u64>, CheckpointError> {
        match Self::peek(path)? {
            Some((owner, step)) if owner == key => Ok(Some(step)),
            Some((owner, _)) => Err(CheckpointError::Invalid(format!(
                "it belongs to job {owner}"
            ))),
            None => Ok(None),
        }
    }

    /// The job key and env step of the checkpoint at `path`, from its first bytes only
    /// (whether to resume is known before the whole file is read); `Ok(None)` where there is
    /// none.
    pub fn peek(path: &Path) -> Result<Option<(String, u64)>, CheckpointError> {
        let io = |source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = match File::open(path) {
            Ok(file) => file,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(e)),
        };
        let mut head = Vec::with_capacity(256);
        file.take(256).read_to_end(&mut head).map_err(io)?;
        Ok(Some(Self::header(&head)?.0))
    }

    /// The job key and step after the magic and version, and the rest of `bytes`.
    fn header(bytes: &[u8]) -> Result<((String, u64), &[u8]), CheckpointError> {
        if bytes.len() < MAGIC.len() + 4 || &bytes[..MAGIC.len()] != MAGIC {
            return Err(CheckpointError::Invalid("not a savo checkpoint".into()));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != FORMAT_VERSION {
            return Err(CheckpointError::Invalid(format!(
                "checkpoint format {version}, this build reads {FORMAT_VERSION}"
            )));
        }
        Ok(postcard::take_from_bytes(&bytes[12..])?)
    }

    /// Parses a whole checkpoint file, checking its magic, version and hash.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, CheckpointError> {
        if bytes.len() < HASH_LEN {
            return Err(CheckpointError::Invalid("not a savo checkpoint".into()));
        }
        let (content, hash) = bytes.split_at(bytes.len() - HASH_LEN);
        if blake3::hash(content).as_bytes() != hash {
            return Err(CheckpointError::Invalid(
                "checksum mismatch (a torn or damaged file)".into(),
            ));
        }
        let ((key, step), body) = Self::header(content)?;
        Ok(Self {
            key,
            step,
            body: body.to_vec(),
        })
    }

    /// Writes the checkpoint of job `key` at env `step` to `out`, its body streamed by
    /// `body`.
    pub fn write(
        out: &mut dyn Write,
        key: &str,
        step: u64,
        body: &mut dyn FnMut(&mut dyn Write) -> Result<(), CheckpointError>,
    ) -> Result<(), CheckpointError> {
        let mut hashed = Hashing {
            inner: out,
            hasher: blake3::Hasher::new(),
        };
        let io = |source| CheckpointError::Io {
            path: PathBuf::new(),
            source,
        };
        hashed.write_all(MAGIC).map_err(io)?;
        hashed
            .write_all(&FORMAT_VERSION.to_le_bytes())
            .map_err(io)?;
        postcard::to_io(&(key, step), &mut hashed)?;
        body(&mut hashed)?;
        let hash = hashed.hasher.finalize();
        hashed.inner.write_all(hash.as_bytes()).map_err(io)
    }

    /// Writes the checkpoint to `path`'s temporary sibling, which the caller renames onto
    /// `path` once the results it covers are stored (a crash leaves the old checkpoint whole);
    /// a write that fails removes its temporary file.
    pub fn write_temporary(
        path: &Path,
        key: &str,
        step: u64,
        body: &mut dyn FnMut(&mut dyn Write) -> Result<(), CheckpointError>,
    ) -> Result<PathBuf, CheckpointError> {
        let temporary = path.with_extension(format!("{step}.tmp"));
        let io = |source| CheckpointError::Io {
            path: temporary.clone(),
            source,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut out = BufWriter::new(File::create(&temporary).map_err(io)?);
        let written = Self::write(&mut out, key, step, body)
            .map_err(|e| match e {
                CheckpointError::Io { source, .. } => io(source),
                other => other,
            })
            .and_then(|()| out.into_inner().map_err(|e| io(e.into_error())))
            .and_then(|file| file.sync_all().map_err(io));
        match written {
            Ok(()) => Ok(temporary),
            Err(e) => {
                let _ = std::fs::remove_file(&temporary);
                Err(e)
            }
        }
    }
}

/// Where the checkpoints of the jobs of database `db` live: `results.sqlite` keeps them in
/// `results.checkpoints/`, one file per job key.
pub fn dir_of(db: &Path) -> PathBuf {
    db.with_extension("checkpoints")
}

/// The checkpoint file of job `key` in `dir`.
pub fn path_of(dir: &Path, key: &str) -> PathBuf {
    dir.join(format!("{key}.ckpt"))
}

/// The job keys with a checkpoint in `dir`.
pub fn keys_in(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut keys: Vec<String> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_suffix(".ckpt").map(str::to_string)
        })
        .collect();
    keys.sort();
    keys
}

/// Removes job `key`'s temporary checkpoint files in `dir` (`KEY.STEP.tmp`), which only a run
/// that died while writing leaves behind.
pub fn remove_temporaries(dir: &Path, key: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(&format!("{key}.")) && name.ends_with(".tmp") {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Writes job `old`'s checkpoint in `dir`, where it has one, as job `new`'s (a job whose key
/// changed: the file names its job inside), verified as it is read; the body is copied as it
/// is and the old file left for the caller to remove. Returns whether there was one.
pub fn copy_job(dir: &Path, old: &str, new: &str) -> Result<bool, CheckpointError> {
    let from = path_of(dir, old);
    let Some(checkpoint) = Checkpoint::read(&from)? else {
        return Ok(false);
    };
    if checkpoint.key != old {
        return Err(CheckpointError::Invalid(format!(
            "{} belongs to job {}",
            from.display(),
            checkpoint.key
        )));
    }
    let to = path_of(dir, new);
    let io = |source| CheckpointError::Io {
        path: to.clone(),
        source,
    };
    let temporary = Checkpoint::write_temporary(&to, new, checkpoint.step, &mut |out| {
        out.write_all(&checkpoint.body).map_err(io)
    })?;
    std::fs::rename(&temporary, &to).map_err(io)?;
    Ok(true)
}

/// A writer that hashes what passes through it.
struct Hashing<'a> {
    inner: &'a mut dyn Write,
    hasher: blake3::Hasher,
}

impl Write for Hashing<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(body: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        Checkpoint::write(&mut out, "abc", 42, &mut |w| {
            w.write_all(body).map_err(|source| CheckpointError::Io {
                path: PathBuf::new(),
                source,
            })
        })
        .unwrap();
        out
    }

    #[test]
    fn a_checkpoint_reads_back_and_refuses_damage() {
        let bytes = file(b"state");
        let read = Checkpoint::from_bytes(&bytes).unwrap();
        assert_eq!((read.key.as_str(), read.step), ("abc", 42));
        assert_eq!(read.body, b"state");
        let mut torn = bytes.clone();
        torn.truncate(bytes.len() - 1);
        assert!(Checkpoint::from_bytes(&torn).is_err());
        let mut flipped = bytes.clone();
        flipped[20] ^= 1;
        let err = Checkpoint::from_bytes(&flipped).unwrap_err().to_string();
        assert!(err.contains("checksum"), "{err}");
        assert!(Checkpoint::from_bytes(b"not a checkpoint at all, no").is_err());
    }

    #[test]
    fn a_job_whose_key_changed_takes_its_checkpoint_along() {
        let dir = tempfile::tempdir().unwrap();
        assert!(!copy_job(dir.path(), "abc", "xyz").unwrap(), "none to copy");
        std::fs::write(path_of(dir.path(), "abc"), file(b"replay and nets")).unwrap();
        assert!(copy_job(dir.path(), "abc", "xyz").unwrap());
        let copied = Checkpoint::read(&path_of(dir.path(), "xyz"))
            .unwrap()
            .unwrap();
        assert_eq!((copied.key.as_str(), copied.step), ("xyz", 42));
        assert_eq!(copied.body, b"replay and nets");
        assert!(
            path_of(dir.path(), "abc").exists(),
            "the caller removes the old one"
        );
        // A file under a key that is another job's is not taken.
        std::fs::write(path_of(dir.path(), "def"), file(b"x")).unwrap();
        let err = copy_job(dir.path(), "def", "uvw").unwrap_err().to_string();
        assert!(err.contains("belongs to job abc"), "{err}");
        assert!(!path_of(dir.path(), "uvw").exists());
    }

    #[test]
    fn the_header_is_read_without_the_body() {
        let dir = tempfile::tempdir().unwrap();
        let path = path_of(dir.path(), "abc");
        assert!(Checkpoint::peek(&path).unwrap().is_none());
        std::fs::write(&path, file(&vec![7; 100_000])).unwrap();
        assert_eq!(Checkpoint::peek(&path).unwrap(), Some(("abc".into(), 42)));
        std::fs::write(&path, b"SAVOCKPT\x09\0\0\0rest").unwrap();
        let err = Checkpoint::peek(&path).unwrap_err().to_string();
        assert!(err.contains("format 9"), "{err}");
        // A write that fails leaves no temporary file behind.
        let failed = Checkpoint::write_temporary(&path, "abc", 7, &mut |_| {
            Err(CheckpointError::Invalid("the disk is full".into()))
        });
        assert!(failed.is_err());
        assert!(!path.with_extension("7.tmp").exists());
        // Only the job's own temporary files go.
        for name in ["abc.10.tmp", "abcd.10.tmp", "other.10.tmp"] {
            std::fs::write(dir.path().join(name), b"half").unwrap();
        }
        remove_temporaries(dir.path(), "abc");
        let mut left: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["abc.ckpt", "abcd.10.tmp", "other.10.tmp"]);
    }

    #[test]
    fn a_walk_restores_what_it_saved_and_checks_its_length() {
        struct Pair(u64, Vec<f32>);
        impl Persist for Pair {
            fn persist(&mut self, s: &mut Snapshot) -> Result<(), CheckpointError> {
                s.value(&mut self.0)?;
                s.value(&mut self.1)
            }
        }
        let parts = Snapshot::save(&mut Pair(7, vec![1.5, -2.0])).unwrap();
        let mut back = Pair(0, Vec::new());
        let device = Device::flex();
        Snapshot::restore(&mut back, parts.clone(), &device).unwrap();
        assert_eq!((back.0, &back.1), (7, &vec![1.5, -2.0]));
        let mut longer = parts.clone();
        longer.push(vec![0]);
        assert!(Snapshot::restore(&mut back, longer, &device).is_err());
        assert!(Snapshot::restore(&mut back, parts[..1].to_vec(), &device).is_err());
    }
}
