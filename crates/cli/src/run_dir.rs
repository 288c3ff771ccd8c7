//! The output folder of a `cairn plan` run: its lock, the removal of an older run's outputs, the
//! partial blueprint written after every placement, the run's fingerprint that `--resume`
//! checks, and the stop flag that SIGINT and SIGTERM set.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use cairn_planner::{AuditRecord, LogLevel, PlanObserver, PlanSummary, Progress, StepEvent, Stone};

use crate::config::ConfigFile;
use crate::layout_file::{LayoutFile, ResumeEntry};

/// The lock file of an output folder.
pub const LOCK_FILE: &str = ".cairn.lock";

/// The files a `cairn plan` run writes into its folder.
pub const OUTPUTS: [&str; 8] = [
    "layout.json",
    "structure.ply",
    "structure.glb",
    "structure.png",
    "settle.json",
    "settle-reversed.json",
    "run.mcap",
    "audit.jsonl",
];

/// An output folder held by this run: no other `cairn plan` can write into it until this is
/// dropped (the operating system releases the lock when the process ends, however it ends).
#[derive(Debug)]
pub struct FolderLock {
    _file: File,
}

/// Creates `dir` if needed and locks it for this run.
///
/// # Errors
/// When the folder cannot be created, or another run holds it.
pub fn lock_folder(dir: &Path) -> anyhow::Result<FolderLock> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating output folder {}", dir.display()))?;
    let path = dir.join(LOCK_FILE);
    let file = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening the lock file {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(FolderLock { _file: file }),
        Err(std::fs::TryLockError::WouldBlock) => anyhow::bail!(
            "output folder {} is in use by another cairn run (it holds {LOCK_FILE}); wait for it \
             or choose another folder with --out",
            dir.display()
        ),
        Err(std::fs::TryLockError::Error(err)) => {
            Err(err).with_context(|| format!("locking {}", path.display()))
        }
    }
}

/// Removes an earlier run's outputs from a locked folder, so none is left looking like this run's
/// (`keep` names one to keep: a resumed run's partial `layout.json`).
///
/// # Errors
/// When a file exists and cannot be removed.
pub fn remove_old_outputs(lock: &FolderLock, dir: &Path, keep: Option<&str>) -> anyhow::Result<()> {
    let names: Vec<&str> = OUTPUTS.into_iter().filter(|name| Some(*name) != keep).collect();
    remove_outputs(lock, dir, &names)
}

/// Removes the files `names` of an earlier run from a locked folder (those that exist).
///
/// # Errors
/// When one exists and cannot be removed.
pub fn remove_outputs(_lock: &FolderLock, dir: &Path, names: &[&str]) -> anyhow::Result<()> {
    for name in names {
        let path = dir.join(name);
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(err) if err.kind() == std::io::ErrorKind::NotFound => {}
            Err(err) => {
                return Err(err)
                    .with_context(|| format!("removing the earlier run's {}", path.display()));
            }
        }
    }
    Ok(())
}

/// 64-bit FNV-1a, a stable hash (the same in every build, unlike std's `DefaultHasher`).
struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }

    fn bytes(&mut self, bytes: &[u8]) {
        // The length first, so that the concatenation of fields is unambiguous.
        for b in (bytes.len() as u64).to_le_bytes().iter().chain(bytes) {
            self.0 ^= u64::from(*b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    fn f64s(&mut self, values: impl IntoIterator<Item = f64>) {
        let bytes: Vec<u8> = values.into_iter().flat_map(|v| v.to_bits().to_le_bytes()).collect();
        self.bytes(&bytes);
    }
}

/// The fingerprint of a run: the cairn version, the config as used (every key, defaults and
/// flags applied; the `[output]` table aside, which changes nothing planned), the seed and every
/// stone as loaded (name, scale, canonical mesh and frame), as 16 hex digits.
///
/// # Errors
/// When the config cannot be encoded.
pub fn fingerprint(effective: &ConfigFile, seed: u64, stones: &[Stone]) -> anyhow::Result<String> {
    let mut config = effective.clone();
    config.output = Default::default();
    let mut h = Fnv::new();
    h.bytes(env!("CARGO_PKG_VERSION").as_bytes());
    h.bytes(&serde_json::to_vec(&config).context("encoding the config")?);
    h.bytes(&seed.to_le_bytes());
    h.bytes(&(stones.len() as u64).to_le_bytes());
    for stone in stones {
        h.bytes(&stone.id.0.to_le_bytes());
        h.bytes(stone.name.as_bytes());
        h.f64s([stone.scale]);
        h.f64s(stone.mesh.vertices().iter().flat_map(|v| [v.x, v.y, v.z]));
        let triangles: Vec<u8> =
            stone.mesh.triangles().iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
        h.bytes(&triangles);
        let frame = stone.canonical_from_file;
        let q = frame.rotation.into_inner();
        let t = frame.translation.vector;
        h.f64s([t.x, t.y, t.z, q.w, q.i, q.j, q.k]);
    }
    Ok(format!("{:016x}", h.0))
}

/// Reads the partial blueprint of `dir` for `--resume`.
///
/// # Errors
/// When there is no readable layout, it is complete, or it holds no resume state.
pub fn read_partial(dir: &Path) -> anyhow::Result<(LayoutFile, ResumeEntry)> {
    let path = dir.join("layout.json");
    if !path.exists() {
        anyhow::bail!("{}: no layout.json to resume in this folder", dir.display());
    }
    let mut layout = LayoutFile::read(&path)?;
    if layout.complete {
        anyhow::bail!("{}: the run is complete; there is nothing to resume", path.display());
    }
    let Some(resume) = layout.resume.take() else {
        anyhow::bail!(
            "{}: this partial blueprint cannot be resumed (it holds no resume state); plan it \
             again",
            path.display()
        );
    };
    Ok((layout, resume))
}

/// The flag SIGINT (Ctrl-C) and SIGTERM set: the run stops before its next draw, keeps its
/// partial blueprint and finishes its recording. A second signal ends the process at once.
///
/// # Errors
/// When the handler cannot be installed.
pub fn stop_on_signals() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(crate::INTERRUPTED_EXIT);
        }
        #[allow(clippy::print_stderr, reason = "the user pressed Ctrl-C: say what happens")]
        {
            eprintln!(
                "\ncairn: stopping after the current step, keeping the partial blueprint \
                 (Ctrl-C again to quit at once)"
            );
        }
    })
    .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

/// Builds the partial `layout.json` of a checkpoint.
pub type PartialLayout<'a> =
    dyn FnMut(&Progress<'_>, &PlanSummary) -> anyhow::Result<LayoutFile> + 'a;

/// At most about this share of a run's time goes into writing checkpoints: a checkpoint is
/// skipped while the time since the last write is under `1 / CHECKPOINT_SHARE` times that write's
/// duration. Writing takes about 0.07 ms per placed stone (14 ms at 100 stones, 36 ms at 600,
/// 170 ms at 2400, debug build), so with steps of a second or so every placement is written, and
/// a killed run loses at most the last `1 / CHECKPOINT_SHARE` write-durations of planning (3.4 s at
/// 2400 stones).
pub const CHECKPOINT_SHARE: f64 = 0.05;

/// The run's observer: forwards everything to the progress bar and recorder, writes the partial
/// blueprint at the checkpoints (after every placement, unless that would take more than
/// [`CHECKPOINT_SHARE`] of the run; always when the run stops), and asks the planner to stop
/// once the stop flag is set (or a checkpoint could not be written).
pub struct RunObserver<'a> {
    /// The progress bar (and the recorder behind it).
    pub inner: &'a mut dyn PlanObserver,
    /// The stop flag.
    pub stop: Arc<AtomicBool>,
    /// Builds the partial blueprint; `None`: no checkpoints are written.
    pub partial: Option<Box<PartialLayout<'a>>>,
    /// Where it goes.
    pub layout_path: PathBuf,
    /// The last partial blueprint written, encoded.
    pub last_json: Option<Vec<u8>>,
    /// The first error writing one; the run stops on it.
    pub error: Option<anyhow::Error>,
    /// When the last checkpoint was written, and how long that took.
    pub last_write: Option<(Instant, Duration)>,
    /// The planner was asked to stop: its next checkpoint is the last, always written.
    pub stopping: bool,
}

impl RunObserver<'_> {
    /// A checkpoint now would be written: writing is on, nothing failed, and the run is stopping
    /// or the last write is more than `1 / CHECKPOINT_SHARE` of its durations ago.
    fn would_write(&self) -> bool {
        self.error.is_none()
            && self.partial.is_some()
            && (self.stopping
                || self.last_write.is_none_or(|(at, took)| {
                    at.elapsed().as_secs_f64() * CHECKPOINT_SHARE >= took.as_secs_f64()
                }))
    }

    fn write(&mut self, progress: &Progress<'_>, summary: &PlanSummary) -> anyhow::Result<()> {
        if !self.would_write() {
            return Ok(());
        }
        let Some(partial) = self.partial.as_mut() else { return Ok(()) };
        let started = Instant::now();
        let file = partial(progress, summary)?;
        let json = serde_json::to_vec_pretty(&file).context("encoding layout.json")?;
        crate::output::write_atomic(&self.layout_path, &json)?;
        self.last_json = Some(json);
        let now = Instant::now();
        self.last_write = Some((now, now - started));
        Ok(())
    }
}

impl PlanObserver for RunObserver<'_> {
    fn on_step(&mut self, event: &StepEvent) {
        self.inner.on_step(event);
    }

    fn on_audit(&mut self, record: &AuditRecord) {
        self.inner.on_audit(record);
    }

    fn on_message(&mut self, level: LogLevel, text: &str) {
        self.inner.on_message(level, text);
    }

    fn wants_checkpoint(&mut self) -> bool {
        self.would_write()
    }

    fn on_checkpoint(&mut self, progress: &Progress<'_>, summary: &PlanSummary) {
        if let Err(err) = self.write(progress, summary) {
            self.error = Some(err);
        }
    }

    fn should_stop(&mut self) -> bool {
        self.stopping = self.error.is_some() || self.stop.load(Ordering::SeqCst);
        self.stopping
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cairn_planner::NoObserver;

    /// A run observer that writes into a folder nobody reads; its partial blueprint fails.
    fn observer(inner: &mut NoObserver, writes: bool) -> RunObserver<'_> {
        let partial: Option<Box<PartialLayout<'_>>> = if writes {
            Some(Box::new(|_: &Progress<'_>, _: &PlanSummary| -> anyhow::Result<LayoutFile> {
                anyhow::bail!("not in this test")
            }))
        } else {
            None
        };
        RunObserver {
            inner,
            stop: Arc::new(AtomicBool::new(false)),
            partial,
            layout_path: PathBuf::from("unused/layout.json"),
            last_json: None,
            error: None,
            last_write: None,
            stopping: false,
        }
    }

    #[test]
    fn a_checkpoint_is_wanted_exactly_when_it_would_be_written() {
        let mut inner = NoObserver;
        assert!(!observer(&mut inner, false).wants_checkpoint(), "nothing to write");
        let mut run = observer(&mut inner, true);
        assert!(run.wants_checkpoint(), "the first");
        // A write of 10 s just now: the next is wanted only after 10 s / 0.05 = 200 s.
        run.last_write = Some((Instant::now(), Duration::from_secs(10)));
        assert!(!run.wants_checkpoint());
        run.stopping = true;
        assert!(run.wants_checkpoint(), "the last, always");
        run.stopping = false;
        // 1 s ago, a write of 40 ms: 1 s · 0.05 = 50 ms ≥ 40 ms.
        let Some(a_second_ago) = Instant::now().checked_sub(Duration::from_secs(1)) else {
            return;
        };
        run.last_write = Some((a_second_ago, Duration::from_millis(40)));
        assert!(run.wants_checkpoint());
        run.error = Some(anyhow::anyhow!("disk full"));
        assert!(!run.wants_checkpoint(), "after a failed write");
    }
}
