//! Editing a task file and saving it (the pendant's Save): a person wrote the file, so an edit
//! keeps their comments, order and layout and changes only the keys it sets. The text goes
//! through `toml_edit`, which keeps every byte it is not asked to change; the save goes
//! through [`fileio::OutputSet`] (staged under a temporary name, then renamed into place).

use std::path::{Path, PathBuf};

use toml_edit::{Array, DocumentMut, Item, Table, Value};

use crate::demo::Demonstration;
use crate::error::{InputError, Problem};
use crate::task::LearningParams;

/// Why a task file was not edited or saved.
#[derive(Debug, thiserror::Error)]
pub enum TaskEditError {
    /// The text is not TOML, or a key the edit sets lies in something that is not a table;
    /// it names the file and line.
    #[error(transparent)]
    Input(#[from] InputError),
    /// The output policy refused the destination, or the OS the write.
    #[error(transparent)]
    Output(#[from] fileio::OutputError),
}

/// A task file's text, open for editing.
#[derive(Debug, Clone)]
pub struct TaskEdit {
    doc: DocumentMut,
}

impl TaskEdit {
    /// Parses `text`, the task file `file` (which errors name, with the line).
    pub fn parse(text: &str, file: &Path) -> Result<TaskEdit, TaskEditError> {
        let error = |line: usize, field: &str, message: String| InputError {
            file: file.to_path_buf(),
            line,
            field: field.to_owned(),
            problem: Box::new(Problem::Syntax { message }),
        };
        let doc = toml_edit::Document::parse(text).map_err(|e| {
            let line = e.span().map_or(1, |s| fileio::line_at(text, s.start));
            error(line, "", e.message().trim().to_owned())
        })?;
        // Checked here, while the spans are known: the edit writes into `[learning]`.
        if let Some(item) = doc.get("learning")
            && !item.is_table_like()
        {
            let line = item.span().map_or(1, |s| fileio::line_at(text, s.start));
            return Err(error(line, "learning", "must be a table".to_owned()).into());
        }
        Ok(TaskEdit {
            doc: doc.into_mut(),
        })
    }

    /// Sets `[learning]`'s `aoi`, `sat`, `forget` (only when below 1 or already written) and
    /// `demonstrations` (adding the table, or a key, when missing). A demonstration in `folder`, where the saved file will sit, is listed by its
    /// file name; one elsewhere by its full path, since the file's relative paths are read
    /// from its own folder. A value keeps the comment written after it.
    pub fn set_learning(
        &mut self,
        learning: &LearningParams,
        demonstrations: &[Demonstration],
        folder: &Path,
    ) {
        let list: Array = demonstrations
            .iter()
            .map(|d| listed_name(&d.file, folder))
            .collect();
        if self.doc.get("learning").is_none() {
            self.doc.insert("learning", Item::Table(Table::new()));
        }
        // `parse` refused a `learning` that is not a table.
        let Some(table) = self
            .doc
            .get_mut("learning")
            .and_then(Item::as_table_like_mut)
        else {
            return;
        };
        set(table, "aoi", Value::from(learning.aoi));
        set(table, "sat", Value::from(learning.sat));
        if learning.forget < 1.0 || table.contains_key("forget") {
            set(table, "forget", Value::from(learning.forget));
        }
        set(table, "demonstrations", Value::Array(list));
    }

    /// The edited text.
    pub fn text(&self) -> String {
        self.doc.to_string()
    }

    /// Writes the edited text to `dest`, staged and renamed into place, never over one of
    /// `inputs` (the files a save must not destroy, such as the demonstrations it lists).
    pub fn save(
        &self,
        dest: &Path,
        inputs: impl IntoIterator<Item = fileio::FileId>,
    ) -> Result<PathBuf, TaskEditError> {
        let text = self.text();
        let mut set = fileio::OutputSet::new(inputs);
        set.write(dest, |w| std::io::Write::write_all(w, text.as_bytes()))?;
        set.commit()?;
        Ok(dest.to_path_buf())
    }
}

/// Replaces `key`'s value, keeping the spacing and comment around the old one.
fn set(table: &mut dyn toml_edit::TableLike, key: &str, mut value: Value) {
    match table.get_mut(key).and_then(Item::as_value_mut) {
        Some(old) => {
            *value.decor_mut() = old.decor().clone();
            *old = value;
        }
        None => {
            table.insert(key, Item::Value(value));
        }
    }
}

/// How a saved task in `folder` names the demonstration `file`.
fn listed_name(file: &Path, folder: &Path) -> String {
    if file.parent() == Some(folder)
        && let Some(name) = file.file_name()
    {
        return name.to_string_lossy().into_owned();
    }
    std::fs::canonicalize(file)
        .unwrap_or_else(|_| file.to_path_buf())
        .display()
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn learning(aoi: f64, sat: f64) -> LearningParams {
        LearningParams {
            aoi,
            sat,
            smoothing: 0.0,
            connect: crate::task::Connect::Fm2,
            method: crate::task::Method::Flow,
            across: crate::task::DEFAULT_ACROSS,
            forget: 1.0,
        }
    }

    /// `text` with `[learning]` set to aoi 0.04, sat 0.6 and the demonstrations `files`
    /// (in the folder `/s`).
    fn edit(text: &str, files: &[&str]) -> String {
        let demos: Vec<Demonstration> = files
            .iter()
            .map(|f| Demonstration::from_points(Path::new(f), 2, vec![0.0; 2]).unwrap())
            .collect();
        let mut e = TaskEdit::parse(text, Path::new("t.toml")).unwrap();
        e.set_learning(&learning(0.04, 0.6), &demos, Path::new("/s"));
        e.text()
    }

    #[test]
    fn only_the_keys_it_sets_change_and_every_comment_stays() {
        let check = |before: &str, files: &[&str], after: &str| {
            assert_eq!(edit(before, files), after, "from {before:?}");
        };
        check(
            "# top\ngoal = [0.6, 0.1]   # where\n\n[learning]\naoi = 0.035  # m: radius\nsat = 0.5\n\
             connect = \"fm2\" # how\ndemonstrations = []\n\n[path]\nstep = 0.001 # m\n",
            &["/s/demo-001.csv", "/s/demo-002.csv"],
            "# top\ngoal = [0.6, 0.1]   # where\n\n[learning]\naoi = 0.04  # m: radius\nsat = 0.6\n\
             connect = \"fm2\" # how\ndemonstrations = [\"demo-001.csv\", \"demo-002.csv\"]\n\n\
             [path]\nstep = 0.001 # m\n",
        );
        // A list over several lines becomes one; a missing key is added to its table.
        check(
            "[learning]\n# the list\ndemonstrations = [\n  \"a.csv\",\n  \"b.csv\",\n]\nsat = 0.3\n",
            &["/s/c.csv"],
            "[learning]\n# the list\ndemonstrations = [\"c.csv\"]\nsat = 0.6\naoi = 0.04\n",
        );
        // No `[learning]`: one is added at the end.
        check(
            "goal = [1, 2] # g\n",
            &[],
            "goal = [1, 2] # g\n\n[learning]\naoi = 0.04\nsat = 0.6\ndemonstrations = []\n",
        );
    }

    #[test]
    fn forget_is_written_only_when_it_forgets_or_was_written() {
        let with = |text: &str, forget: f64| {
            let mut e = TaskEdit::parse(text, Path::new("t.toml")).unwrap();
            let params = LearningParams {
                forget,
                ..learning(0.04, 0.6)
            };
            e.set_learning(&params, &[], Path::new("/s"));
            e.text()
        };
        assert!(
            !with(
                "[learning]
",
                1.0
            )
            .contains("forget")
        );
        assert_eq!(
            with(
                "[learning]
",
                0.5
            ),
            "[learning]
aoi = 0.04
sat = 0.6
forget = 0.5
demonstrations = []
"
        );
        assert_eq!(
            with(
                "[learning]
forget = 0.5 # retaught
",
                1.0
            ),
            "[learning]
forget = 1.0 # retaught
aoi = 0.04
sat = 0.6
demonstrations = []
"
        );
    }

    #[test]
    fn a_demonstration_elsewhere_is_listed_by_its_path_and_quoted() {
        let text = edit("[learning]\n", &["/elsewhere/it \"is\".csv", "/s/x.csv"]);
        let doc: DocumentMut = text.parse().unwrap();
        let list = doc["learning"]["demonstrations"].as_array().unwrap();
        let names: Vec<&str> = list.iter().filter_map(Value::as_str).collect();
        assert_eq!(names, ["/elsewhere/it \"is\".csv", "x.csv"]);
    }

    #[test]
    fn a_malformed_file_is_named_with_its_line() {
        let check = |text: &str, want: &str| {
            let err = TaskEdit::parse(text, Path::new("dir/task.toml")).unwrap_err();
            assert_eq!(err.to_string(), want, "{text:?}");
        };
        check(
            "goal = [1, 2]\n\n[learning\naoi = 1\n",
            "dir/task.toml:3: unclosed table, expected `]`",
        );
        check(
            "# learning in the wrong place\nlearning = 3\n",
            "dir/task.toml:2: learning: must be a table",
        );
    }

    #[test]
    fn a_save_replaces_the_file_and_never_writes_over_an_input() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("task.toml");
        let demo = dir.path().join("demo-001.csv");
        std::fs::write(&dest, "old").unwrap();
        std::fs::write(&demo, "t,x\n").unwrap();
        let mut e = TaskEdit::parse("# kept\n[learning]\n", Path::new("t.toml")).unwrap();
        e.set_learning(&learning(0.04, 0.6), &[], dir.path());
        assert_eq!(e.save(&dest, []).unwrap(), dest);
        assert_eq!(std::fs::read_to_string(&dest).unwrap(), e.text());
        let inputs = fileio::FileId::of_path(&demo);
        let err = e.save(&demo, inputs).unwrap_err();
        assert!(
            matches!(&err, TaskEditError::Output(fileio::OutputError::IsInput { path }) if *path == demo),
            "{err:?}"
        );
        assert_eq!(std::fs::read_to_string(&demo).unwrap(), "t,x\n");
        let mut left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        left.sort();
        assert_eq!(
            left,
            ["demo-001.csv", "task.toml"],
            "no temporary file left"
        );
    }
}
