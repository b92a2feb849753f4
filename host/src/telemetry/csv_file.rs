//! The CSV side of telemetry (columns in [`super`]): the header and the file sink of the writer
//! thread.

use super::{Sample, TelemetryError};
use crate::model::MAX_DOF;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub(super) struct CsvSink {
    path: PathBuf,
    w: BufWriter<File>,
    /// Joint count and task columns, fixed by the first sample.
    layout: Option<(usize, bool)>,
}

/// The CSV header for `n` joints, with or without the task columns (see the module doc).
pub fn csv_header(n: usize, task: bool) -> String {
    let mut h = String::from("t,cycle");
    for name in ["q_d", "qd_d", "qdd_d", "q", "qd", "tau", "e"] {
        for i in 1..=n {
            h.push_str(&format!(",{name}{i}"));
        }
    }
    h.push_str(",err_norm,deadline_miss");
    if task {
        h.push_str(
            ",pos_d_x,pos_d_y,pos_d_z,quat_d_w,quat_d_x,quat_d_y,quat_d_z,pos_x,pos_y,pos_z,\
             quat_w,quat_x,quat_y,quat_z,clik_pos_err,clik_ori_err,tool_pos_err",
        );
    }
    h
}

impl CsvSink {
    pub(super) fn create(path: &Path) -> Result<Self, TelemetryError> {
        let f = File::create(path).map_err(|source| TelemetryError::Io { path: path.into(), source })?;
        Ok(CsvSink { path: path.into(), w: BufWriter::new(f), layout: None })
    }

    pub(super) fn write(&mut self, s: &Sample) -> Result<(), TelemetryError> {
        self.write_inner(s).map_err(|source| TelemetryError::Io { path: self.path.clone(), source })
    }

    fn write_inner(&mut self, s: &Sample) -> std::io::Result<()> {
        let (n, task) = match self.layout {
            Some(l) => l,
            None => {
                let l = (s.n.min(MAX_DOF), s.task.is_some());
                writeln!(self.w, "{}", csv_header(l.0, l.1))?;
                self.layout = Some(l);
                l
            }
        };
        let w = &mut self.w;
        write!(w, "{},{}", s.t, s.cycle)?;
        for a in [&s.q_d, &s.qd_d, &s.qdd_d, &s.q, &s.qd, &s.tau, &s.e] {
            for x in &a[..n] {
                write!(w, ",{x}")?;
            }
        }
        write!(w, ",{},{}", s.err_norm(), u8::from(s.deadline_miss))?;
        if task {
            match &s.task {
                Some(ts) => {
                    for x in ts.pos_d.iter().chain(&ts.quat_d).chain(&ts.pos).chain(&ts.quat) {
                        write!(w, ",{x}")?;
                    }
                    write!(w, ",{},{},{}", ts.clik_pos_err, ts.clik_ori_err, ts.tool_pos_err())?;
                }
                None => w.write_all(&[b','; 17])?,
            }
        }
        writeln!(w)
    }

    pub(super) fn finish(mut self) -> Result<(), TelemetryError> {
        self.w.flush().map_err(|source| TelemetryError::Io { path: self.path.clone(), source })
    }
}
