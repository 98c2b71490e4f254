//! Writing: a run's outputs appear together or not at all, never over one of the run's
//! inputs, and never over anything that is not a regular file.
//!
//! An [`OutputSet`] writes each output under a temporary name beside its destination
//! (`.NAME.PID.tmp`), then [`OutputSet::commit`] renames them all into place. Every
//! destination is checked before anything is written and again before the renames: it must
//! not exist, or be a regular file (a symbolic link, directory, FIFO or device is refused,
//! by its kind), and it must not be the same file (device and inode) as an input of the run.
//! On any failure, and when a set is dropped uncommitted, its temporary files are removed,
//! so the previous outputs stay as they were and nothing is left behind. Errors name the
//! destination as given, never the temporary name.

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::input::{FileId, Kind};

/// Why an output was not written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OutputError {
    /// The destination exists and is not a regular file.
    #[error("{path} is {kind}: only a regular file is replaced by an output")]
    NotReplaceable {
        /// The destination as given.
        path: PathBuf,
        /// What is there.
        kind: Kind,
    },
    /// The destination is one of the run's inputs (the same file, by device and inode).
    #[error("{path} is also an input of this run: writing it would destroy the input")]
    IsInput {
        /// The destination as given.
        path: PathBuf,
    },
    /// The destination's folder does not exist (or is not a folder).
    #[error("cannot write {path}: the folder {folder} does not exist")]
    NoFolder {
        /// The destination as given.
        path: PathBuf,
        /// Its folder.
        folder: PathBuf,
    },
    /// An output folder path that exists and is not a folder.
    #[error("{path} is {kind}, not a folder")]
    NotAFolder {
        /// The folder as given.
        path: PathBuf,
        /// What is there.
        kind: Kind,
    },
    /// The OS refused to create, write or rename.
    #[error("cannot write {path}: {message}")]
    Io {
        /// The destination (or folder) as given.
        path: PathBuf,
        /// What the OS or the encoder said.
        message: String,
    },
}

struct Staged {
    tmp: PathBuf,
    dest: PathBuf,
}

/// The outputs of one run, staged under temporary names until [`OutputSet::commit`].
pub struct OutputSet {
    inputs: Vec<FileId>,
    staged: Vec<Staged>,
}

impl std::fmt::Debug for OutputSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OutputSet")
            .field("inputs", &self.inputs.len())
            .field(
                "staged",
                &self.staged.iter().map(|s| &s.dest).collect::<Vec<_>>(),
            )
            .finish()
    }
}

impl OutputSet {
    /// A set that refuses to write over any of `inputs` (ids of the files the run read).
    pub fn new(inputs: impl IntoIterator<Item = FileId>) -> OutputSet {
        OutputSet {
            inputs: inputs.into_iter().collect(),
            staged: Vec::new(),
        }
    }

    /// Checks that `dest` may be replaced: absent, or a regular file that is no input.
    pub fn check(&self, dest: &Path) -> Result<(), OutputError> {
        match std::fs::symlink_metadata(dest) {
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                let folder = match dest.parent() {
                    Some(p) if !p.as_os_str().is_empty() => p,
                    _ => Path::new("."),
                };
                if std::fs::metadata(folder).is_ok_and(|m| m.is_dir()) {
                    Ok(())
                } else {
                    Err(OutputError::NoFolder {
                        path: dest.to_path_buf(),
                        folder: folder.to_path_buf(),
                    })
                }
            }
            Err(e) => Err(OutputError::Io {
                path: dest.to_path_buf(),
                message: e.to_string(),
            }),
            Ok(meta) => match Kind::of(&meta) {
                Kind::File if self.inputs.contains(&FileId::of(&meta)) => {
                    Err(OutputError::IsInput {
                        path: dest.to_path_buf(),
                    })
                }
                Kind::File => Ok(()),
                kind => Err(OutputError::NotReplaceable {
                    path: dest.to_path_buf(),
                    kind,
                }),
            },
        }
    }

    /// Writes one output under a temporary name beside `dest` through `write`; it replaces
    /// `dest` only at [`OutputSet::commit`].
    pub fn write(
        &mut self,
        dest: &Path,
        write: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
    ) -> Result<(), OutputError> {
        self.check(dest)?;
        if self.staged.iter().any(|s| s.dest == dest) {
            return Err(OutputError::Io {
                path: dest.to_path_buf(),
                message: "written twice in one run".to_string(),
            });
        }
        let mut name = std::ffi::OsString::from(".");
        name.push(dest.file_name().unwrap_or_default());
        name.push(format!(".{}.tmp", std::process::id()));
        let tmp = dest.with_file_name(name);
        let fail = |e: io::Error| OutputError::Io {
            path: dest.to_path_buf(),
            message: e.to_string(),
        };
        // `create_new`: never follows or truncates anything already at the temporary name.
        let file = match OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                std::fs::remove_file(&tmp).map_err(fail)?;
                OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&tmp)
                    .map_err(fail)?
            }
            Err(e) => return Err(fail(e)),
        };
        // Registered before writing, so a failure below removes it.
        self.staged.push(Staged {
            tmp: tmp.clone(),
            dest: dest.to_path_buf(),
        });
        let mut out = BufWriter::with_capacity(1 << 16, file);
        write(&mut out).map_err(fail)?;
        out.flush().map_err(fail)?;
        Ok(())
    }

    /// Renames every staged output into place, after checking every destination once more;
    /// returns the destinations in the order they were written.
    pub fn commit(mut self) -> Result<Vec<PathBuf>, OutputError> {
        for s in &self.staged {
            self.check(&s.dest)?;
        }
        let staged = std::mem::take(&mut self.staged);
        let mut done = Vec::with_capacity(staged.len());
        let mut rest = staged.into_iter();
        while let Some(s) = rest.next() {
            if let Err(e) = std::fs::rename(&s.tmp, &s.dest) {
                // Put the rest back so `drop` removes their temporary files.
                let _ = std::fs::remove_file(&s.tmp);
                self.staged = rest.collect();
                return Err(OutputError::Io {
                    path: s.dest,
                    message: e.to_string(),
                });
            }
            done.push(s.dest);
        }
        Ok(done)
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        for s in &self.staged {
            // Ours, and useless once the set is not committed.
            let _ = std::fs::remove_file(&s.tmp);
        }
    }
}

/// Makes sure `dir` is a folder to write outputs into, creating it (and its parents) when
/// missing; anything else at that path is refused by its kind.
pub fn prepare_folder(dir: &Path) -> Result<(), OutputError> {
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(m) => Err(OutputError::NotAFolder {
            path: dir.to_path_buf(),
            kind: Kind::of(&m),
        }),
        Err(_) => {
            // A dangling symbolic link, say: name it rather than create through it.
            if let Ok(m) = std::fs::symlink_metadata(dir) {
                return Err(OutputError::NotAFolder {
                    path: dir.to_path_buf(),
                    kind: Kind::of(&m),
                });
            }
            std::fs::create_dir_all(dir).map_err(|e| OutputError::Io {
                path: dir.to_path_buf(),
                message: e.to_string(),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn outputs_appear_together_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::write(&a, "old a").unwrap();
        std::fs::write(&b, "old b").unwrap();
        let mut set = OutputSet::new([]);
        set.write(&a, |w| w.write_all(b"new a")).unwrap();
        let err = set
            .write(&b, |_| Err(io::Error::other("disk full")))
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            format!("cannot write {}: disk full", b.display())
        );
        drop(set);
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
        assert_eq!(names(dir.path()), ["a", "b"]);

        let mut set = OutputSet::new([]);
        set.write(&a, |w| w.write_all(b"new a")).unwrap();
        set.write(&b, |w| w.write_all(b"new b")).unwrap();
        assert_eq!(set.commit().unwrap(), [a.clone(), b.clone()]);
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "new b");
        assert_eq!(names(dir.path()), ["a", "b"]);
    }

    #[test]
    fn inputs_links_and_special_files_are_never_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.npy");
        std::fs::write(&input, "data").unwrap();
        let hard = dir.path().join("hard.npy");
        std::fs::hard_link(&input, &hard).unwrap();
        let link = dir.path().join("link.npy");
        std::os::unix::fs::symlink(&input, &link).unwrap();
        let set = OutputSet::new(FileId::of_path(&input));
        for p in [&input, &hard] {
            assert!(matches!(set.check(p), Err(OutputError::IsInput { .. })));
        }
        assert!(matches!(
            set.check(&link),
            Err(OutputError::NotReplaceable {
                kind: Kind::Symlink,
                ..
            })
        ));
        assert!(matches!(
            set.check(dir.path()),
            Err(OutputError::NotReplaceable {
                kind: Kind::Directory,
                ..
            })
        ));
        let err = set.check(&dir.path().join("no/such/x.npy")).unwrap_err();
        assert!(matches!(err, OutputError::NoFolder { .. }), "{err}");
        assert!(err.to_string().contains("no/such/x.npy"), "{err}");
    }
}
