//! Mutation fuzzing of the file readers, on stable Rust: the OBJ and PLY stone readers, the config
//! loader and the layout reader.
//!
//! Each target starts from its corpus in `tests/fuzz_corpus/<target>/` (small valid and broken
//! files), then mutates corpus files (bit flips, interesting bytes and numbers, deleted, repeated
//! and spliced chunks) with a seeded generator for a bounded time. The property for every input:
//! no panic, no hang (each input within [`MAX_INPUT_S`]), and either it loads or its error is one
//! line that names a file. Failing inputs are kept in `target/fuzz-failures/` to replay.
//!
//! The corpus alone runs with every `cargo test`; the mutation runs are ignored tests run by
//! `.ci/run` for `CAIRN_FUZZ_SECONDS` seconds a target (default 20), from seed `CAIRN_FUZZ_SEED`
//! (default 1).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The longest one input may take, seconds: more is a hang.
const MAX_INPUT_S: f64 = 10.0;

/// A small deterministic generator (SplitMix64).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Numbers that break readers: zero, signs, extremes, non-finite spellings, huge counts.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "2",
    "255",
    "256",
    "65535",
    "65536",
    "4294967295",
    "4294967296",
    "2147483647",
    "-2147483648",
    "9223372036854775807",
    "18446744073709551616",
    "1e308",
    "-1e308",
    "1e-308",
    "1e400",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e9",
    "0.0000001",
    "1.5",
    "-0.5",
    "3e38",
    "99999999999",
    "",
];

/// Bytes that break binary readers.
const BYTES: &[u8] = &[0x00, 0xFF, 0x7F, 0x80, 0x01, b'\n', b' ', b'-', b'.', b'e', b'"', b'['];

/// One to four stacked mutations of `input`, splicing from `corpus` at times.
fn mutate(input: &[u8], corpus: &[Vec<u8>], rng: &mut Rng) -> Vec<u8> {
    let mut data = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = data.len();
        match rng.below(9) {
            // Flip a bit.
            0 if len > 0 => {
                let i = rng.below(len);
                data[i] ^= 1 << rng.below(8);
            }
            // An interesting byte.
            1 if len > 0 => {
                let i = rng.below(len);
                data[i] = BYTES[rng.below(BYTES.len())];
            }
            // Delete a chunk.
            2 if len > 0 => {
                let i = rng.below(len);
                let n = 1 + rng.below((len - i).min(64));
                data.drain(i..i + n);
            }
            // Repeat a chunk.
            3 if len > 0 => {
                let i = rng.below(len);
                let n = 1 + rng.below((len - i).min(64));
                let chunk = data[i..i + n].to_vec();
                let at = rng.below(len + 1);
                data.splice(at..at, chunk);
            }
            // Splice in a chunk of another corpus file.
            4 if !corpus.is_empty() => {
                let other = &corpus[rng.below(corpus.len())];
                if !other.is_empty() {
                    let i = rng.below(other.len());
                    let n = 1 + rng.below((other.len() - i).min(128));
                    let at = rng.below(len + 1);
                    data.splice(at..at, other[i..i + n].iter().copied());
                }
            }
            // Truncate.
            5 if len > 0 => data.truncate(rng.below(len)),
            // Overwrite four bytes with an extreme u32 / f32 (binary formats).
            6 if len >= 4 => {
                let i = rng.below(len - 3);
                let word: [u8; 4] = match rng.below(5) {
                    0 => u32::MAX.to_le_bytes(),
                    1 => f32::NAN.to_le_bytes(),
                    2 => f32::INFINITY.to_be_bytes(),
                    3 => 0x7FFF_FFFFu32.to_be_bytes(),
                    _ => (rng.next() as u32).to_le_bytes(),
                };
                data[i..i + 4].copy_from_slice(&word);
            }
            // Replace a number (a run of digits, signs, dots and exponents) by an interesting one.
            _ => {
                let numbers: Vec<(usize, usize)> = number_spans(&data);
                if let Some(&(a, b)) = numbers.get(rng.below(numbers.len().max(1))) {
                    let with = NUMBERS[rng.below(NUMBERS.len())].as_bytes().to_vec();
                    data.splice(a..b, with);
                }
            }
        }
    }
    data
}

/// The byte ranges of the number-like tokens of `data`.
fn number_spans(data: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < data.len() {
        if data[i].is_ascii_digit() {
            let mut a = i;
            if a > 0 && data[a - 1] == b'-' {
                a -= 1;
            }
            while i < data.len() && (data[i].is_ascii_alphanumeric() || b".+-".contains(&data[i])) {
                i += 1;
            }
            spans.push((a, i));
        } else {
            i += 1;
        }
    }
    spans
}

/// The corpus of `target`, sorted by name.
fn corpus(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fuzz_corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.expect("a corpus entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{}: empty corpus", dir.display());
    files
        .into_iter()
        .map(|p| {
            let name = p.file_name().expect("a name").to_string_lossy().into_owned();
            (name, std::fs::read(&p).expect("a corpus file"))
        })
        .collect()
}

/// Seconds of mutation a target gets, from `CAIRN_FUZZ_SECONDS` (default 20).
fn budget() -> Duration {
    let seconds = std::env::var("CAIRN_FUZZ_SECONDS").ok().and_then(|s| s.parse::<f64>().ok());
    Duration::from_secs_f64(seconds.unwrap_or(20.0).max(0.0))
}

/// The generator's seed, from `CAIRN_FUZZ_SEED` (default 1).
fn seed() -> u64 {
    std::env::var("CAIRN_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(1)
}

/// What a target does with one input file: `Ok` when it loads, else the error as the CLI would
/// print it.
type Target = fn(&Path) -> Result<(), String>;

/// Runs `run` on every corpus file of `target`, then on mutations of them for `budget`; panics
/// listing every input that broke the property (kept in `target/fuzz-failures/`).
fn fuzz(target: &str, file_name: &str, run: Target, budget: Duration) {
    let failures = failures(target, file_name, run, budget);
    assert!(failures.is_empty(), "fuzz {target}:\n{}", failures.join("\n"));
}

/// The inputs of [`fuzz`] that broke the property (at most 20), each with the problem.
fn failures(target: &str, file_name: &str, run: Target, budget: Duration) -> Vec<String> {
    let corpus = corpus(target);
    let bytes: Vec<Vec<u8>> = corpus.iter().map(|(_, b)| b.clone()).collect();
    let dir = tempfile::tempdir().expect("a temp dir");
    prepare(dir.path());
    let path = dir.path().join(file_name);
    let mut rng = Rng(seed() ^ target.bytes().fold(0u64, |h, b| h.wrapping_mul(31) ^ u64::from(b)));
    let mut failures = Vec::new();
    let (mut runs, mut loaded) = (0usize, 0usize);
    let started = Instant::now();
    let mut next = 0;
    loop {
        let input = if next < corpus.len() {
            next += 1;
            bytes[next - 1].clone()
        } else if started.elapsed() < budget {
            mutate(&bytes[rng.below(bytes.len())], &bytes, &mut rng)
        } else {
            break;
        };
        let input = substitute(&input, dir.path());
        std::fs::write(&path, &input).expect("writing the input");
        let t0 = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| run(&path)));
        let seconds = t0.elapsed().as_secs_f64();
        runs += 1;
        let problem = match outcome {
            Err(panic) => Some(format!("panicked: {}", panic_message(&*panic))),
            Ok(_) if seconds > MAX_INPUT_S => Some(format!("took {seconds:.1} s")),
            Ok(Ok(())) => {
                loaded += 1;
                None
            }
            Ok(Err(message)) => check_message(&message, file_name, dir.path()),
        };
        if let Some(problem) = problem {
            let keep = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../target/fuzz-failures")
                .join(format!("{target}-{}-{file_name}", failures.len()));
            if let Some(parent) = keep.parent() {
                std::fs::create_dir_all(parent).ok();
            }
            std::fs::write(&keep, &input).ok();
            failures.push(format!("{}: {problem}", keep.display()));
            if failures.len() >= 20 {
                break;
            }
        }
    }
    #[allow(clippy::print_stderr, reason = "the fuzzer's one summary line")]
    {
        eprintln!(
            "fuzz {target}: {runs} inputs in {:.1} s, {loaded} loaded, {} failures",
            started.elapsed().as_secs_f64(),
            failures.len()
        );
    }
    failures
}

/// The property of an error: one line, naming the input file or a file in its folder.
fn check_message(message: &str, file_name: &str, dir: &Path) -> Option<String> {
    if message.contains('\n') {
        return Some(format!("error of more than one line: {message:?}"));
    }
    let dir = dir.to_string_lossy();
    if !(message.contains(file_name) || message.contains(dir.as_ref())) {
        return Some(format!("error names no file: {message:?}"));
    }
    None
}

fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a non-string panic".to_string())
}

/// The files every target's inputs may refer to: two stones in `stones/`.
fn prepare(dir: &Path) {
    let obj = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fuzz_corpus/obj");
    std::fs::create_dir_all(dir.join("stones")).expect("stones/");
    for name in ["cube.obj", "tetra.obj"] {
        std::fs::copy(obj.join(name), dir.join("stones").join(name)).expect("a corpus stone");
    }
}

/// `@MESH_ROOT@` in an input (the layouts' `mesh_root`) becomes the input's folder.
fn substitute(input: &[u8], dir: &Path) -> Vec<u8> {
    let text = String::from_utf8_lossy(input);
    if !text.contains("@MESH_ROOT@") {
        return input.to_vec();
    }
    let root = serde_json::to_string(&dir.to_string_lossy()).expect("a path");
    text.replace("@MESH_ROOT@", root.trim_matches('"')).into_bytes()
}

/// A stone file as `cairn plan` loads it: the stock of that one file.
fn stone(path: &Path) -> Result<(), String> {
    crate::stock::load_stones(path, 1.0, true, None, crate::stock::ScaleSource::Flag)
        .map(|_| ())
        .map_err(|e| format!("{e:#}"))
}

/// A config as `cairn plan` reads it: parsed, then validated into settings.
fn config(path: &Path) -> Result<(), String> {
    let loaded = crate::config::LoadedConfig::read(path).map_err(|e| format!("{e:#}"))?;
    crate::config::validate::validate(&loaded, &crate::config::validate::Flags::default())
        .map(|_| ())
        .map_err(|e| format!("{e:#}"))
}

/// A layout as `cairn settle` and `cairn check` read it: the file, its config, its stones, and
/// every placement's pose.
fn layout(path: &Path) -> Result<(), String> {
    let loaded = crate::cmd_settle::load_layout(path).map_err(|e| format!("{e:#}"))?;
    let placed = loaded.placed();
    assert!(
        placed.iter().all(|(_, pose)| pose.translation.vector.iter().all(|x| x.is_finite())),
        "a loaded layout has a non-finite pose"
    );
    Ok(())
}

/// The harness itself: a reader that panics on some inputs, and one whose errors name no file,
/// are both caught.
#[test]
fn fuzz_harness_catches_panics_and_unnamed_errors() {
    fn panics_on_faces(path: &Path) -> Result<(), String> {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        assert!(!text.contains("\nf "), "a face");
        Ok(())
    }
    fn names_nothing(_: &Path) -> Result<(), String> {
        Err("something is wrong".to_string())
    }
    let found = failures("obj", "input.obj", panics_on_faces, Duration::ZERO);
    assert!(!found.is_empty() && found.iter().all(|f| f.contains("panicked: a face")), "{found:?}");
    let found = failures("obj", "input.obj", names_nothing, Duration::ZERO);
    assert!(!found.is_empty() && found.iter().all(|f| f.contains("names no file")), "{found:?}");
    assert!(check_message("a\nb input.obj", "input.obj", Path::new("/x")).is_some());
}

#[test]
fn fuzz_corpus_obj() {
    fuzz("obj", "input.obj", stone, Duration::ZERO);
}

#[test]
fn fuzz_corpus_ply() {
    fuzz("ply", "input.ply", stone, Duration::ZERO);
}

#[test]
fn fuzz_corpus_toml() {
    fuzz("toml", "input.toml", config, Duration::ZERO);
}

#[test]
fn fuzz_corpus_layout() {
    fuzz("layout", "input.json", layout, Duration::ZERO);
}

#[test]
#[ignore = "CAIRN_FUZZ_SECONDS=20 cargo test -p cairn fuzz_mutations -- --ignored"]
fn fuzz_mutations_obj() {
    fuzz("obj", "input.obj", stone, budget());
}

#[test]
#[ignore = "CAIRN_FUZZ_SECONDS=20 cargo test -p cairn fuzz_mutations -- --ignored"]
fn fuzz_mutations_ply() {
    fuzz("ply", "input.ply", stone, budget());
}

#[test]
#[ignore = "CAIRN_FUZZ_SECONDS=20 cargo test -p cairn fuzz_mutations -- --ignored"]
fn fuzz_mutations_toml() {
    fuzz("toml", "input.toml", config, budget());
}

#[test]
#[ignore = "CAIRN_FUZZ_SECONDS=20 cargo test -p cairn fuzz_mutations -- --ignored"]
fn fuzz_mutations_layout() {
    fuzz("layout", "input.json", layout, budget());
}
