//! Where the data of an identification job come from: one description of a data file (a
//! dataset CSV or a log) and the channels to take from it, read the same way for training,
//! held-out and selection data.

use std::path::{Path, PathBuf};

use crate::data::log::Format;
use crate::data::open::{sniff, OpenOptions};
use crate::data::{DataError, Dataset};
use crate::ident;

/// A data file and how to turn it into a dataset: a dataset CSV (uniform grid, header row) is
/// read as it is; a log (tlog, ULog, DataFlash, or a CSV given with a preset) goes through
/// [`crate::data::open`] with [`Source::options`].
#[derive(Debug, Clone)]
pub struct Source {
    /// The file.
    pub path: PathBuf,
    /// Channels, preset, window, gaps and grid rate (the log flags).
    pub options: OpenOptions,
}

/// A dataset read from a [`Source`], with the model's channel names.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The dataset.
    pub dataset: Dataset,
    /// Input channel names (the preset's first, then the named ones).
    pub inputs: Vec<String>,
    /// Output channel names.
    pub outputs: Vec<String>,
    /// What the reader did (window, gaps, resampling), one line each.
    pub notes: Vec<String>,
    /// What may make the data unfit for identification (channels resampled above their
    /// recorded rate, inputs that hardly vary), one line each; [`Source::load`] also logs each
    /// with `tracing::warn!`, so `mavid identify` prints them.
    pub warnings: Vec<String>,
}

/// Why a data file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The file could not be opened.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// No channels were named for a dataset CSV.
    #[error("{path}: name the model's channels with --inputs and --outputs (or use --preset attitude on a log)")]
    NoChannels {
        /// The file.
        path: String,
    },
    /// A dataset CSV is malformed.
    #[error(transparent)]
    Csv(#[from] crate::data::csv::CsvError),
    /// The reader refused the file.
    #[error("{path}: {source}")]
    Data {
        /// The file.
        path: String,
        /// What was wrong.
        source: DataError,
    },
}

impl Source {
    /// A source with the given log options.
    pub fn new(path: impl Into<PathBuf>, options: OpenOptions) -> Source {
        Source {
            path: path.into(),
            options,
        }
    }

    /// Read the training data: a dataset CSV needs `--inputs`/`--outputs`; a log may take them
    /// from a preset.
    pub fn load(&self) -> Result<Loaded, SourceError> {
        let name = self.path.display().to_string();
        let format = self.format()?;
        let o = &self.options;
        if matches!(format, None | Some(Format::Csv)) && o.preset.is_none() {
            if o.inputs.is_empty() || o.outputs.is_empty() {
                return Err(SourceError::NoChannels { path: name });
            }
            let dataset = self.read_dataset_csv()?;
            let warnings = crate::data::open::input_warnings(&dataset, &o.inputs);
            return Ok(warned(Loaded {
                dataset,
                inputs: o.inputs.clone(),
                outputs: o.outputs.clone(),
                notes: Vec::new(),
                warnings,
            }));
        }
        let opened = crate::data::open(&self.path, &self.log_options(&o.inputs))
            .map_err(|source| SourceError::Data { path: name, source })?;
        let mut loaded = Loaded {
            dataset: opened.dataset,
            inputs: opened.inputs,
            outputs: opened.outputs,
            notes: opened.notes,
            warnings: opened.warnings,
        };
        if o.preset.is_some() && o.outputs.is_empty() {
            leave_out_still_pairs(&mut loaded);
        }
        Ok(warned(loaded))
    }

    /// Read another data file (held-out or selection data) for a model with these channels:
    /// a `.csv` as a dataset CSV, a log through [`crate::data::open`] with exactly these
    /// channels and this source's window, rate and gap settings. The pseudo-input
    /// [`ident::AFFINE_INPUT`] is not looked for in logs.
    pub fn load_channels(
        &self,
        inputs: &[String],
        outputs: &[String],
    ) -> Result<Dataset, SourceError> {
        let is_csv = self
            .path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        if is_csv || (inputs.is_empty() && outputs.is_empty()) {
            return self.read_dataset_csv();
        }
        let mut o = self.log_options(inputs);
        o.preset = None;
        o.outputs = outputs.to_vec();
        crate::data::open(&self.path, &o)
            .map(|opened| opened.dataset)
            .map_err(|source| SourceError::Data {
                path: self.path.display().to_string(),
                source,
            })
    }

    /// The options for [`crate::data::open`] with these inputs (without the pseudo-input `1`,
    /// which is no channel of a log: the identification supplies it).
    fn log_options(&self, inputs: &[String]) -> OpenOptions {
        OpenOptions {
            inputs: inputs
                .iter()
                .filter(|n| n.as_str() != ident::AFFINE_INPUT)
                .cloned()
                .collect(),
            ..self.options.clone()
        }
    }

    fn read_dataset_csv(&self) -> Result<Dataset, SourceError> {
        Ok(crate::data::csv::read_csv(
            &self.path,
            self.options.csv_sample_time,
        )?)
    }

    /// The format forced by the options, else sniffed from the first bytes.
    fn format(&self) -> Result<Option<Format>, SourceError> {
        if self.options.format.is_some() {
            return Ok(self.options.format);
        }
        Ok(sniff(&self.path, &head(&self.path)?))
    }
}

/// Leave out of a preset's channels every setpoint → attitude pair (input j → output j) that
/// does not vary at all over the data — an axis the flight held, on a simulator whose attitude
/// is exactly the trim — with a warning, as long as one pair is left (else the identification's
/// own error says which channel is constant). Nothing can be identified on such a pair, and a
/// fit figure of a constant signal is undefined. A pair where either channel varies stays.
fn leave_out_still_pairs(loaded: &mut Loaded) {
    let d = &loaded.dataset;
    let still = |name: &str| {
        d.index_of(name)
            .is_some_and(|c| ident::auto::constant::is_constant(d.values.column(c).as_slice()))
    };
    let pairs = loaded.outputs.len().min(loaded.inputs.len());
    let held: Vec<usize> = (0..pairs)
        .filter(|&j| still(&loaded.inputs[j]) && still(&loaded.outputs[j]))
        .collect();
    if held.is_empty() || held.len() == loaded.outputs.len() {
        return;
    }
    for &j in &held {
        // The reader's warning that this input does not vary is said by this one instead.
        let about = format!("input {} ", loaded.inputs[j]);
        loaded.warnings.retain(|w| !w.starts_with(&about));
        loaded.warnings.push(format!(
            "`{}` → `{}` left out: neither varies in the data (an axis the flight held); name \
             the channels with --inputs and --outputs to choose others",
            loaded.inputs[j], loaded.outputs[j]
        ));
    }
    for &j in held.iter().rev() {
        loaded.inputs.remove(j);
        loaded.outputs.remove(j);
    }
}

/// `loaded`, after logging each of its warnings.
fn warned(loaded: Loaded) -> Loaded {
    for w in &loaded.warnings {
        tracing::warn!("{w}");
    }
    loaded
}

/// The first 64 bytes of a file.
fn head(path: &Path) -> Result<Vec<u8>, SourceError> {
    use std::io::Read;
    let mut buf = vec![0u8; 64];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut buf))
        .map_err(|source| SourceError::Io {
            path: path.display().to_string(),
            source,
        })?;
    buf.truncate(n);
    Ok(buf)
}
