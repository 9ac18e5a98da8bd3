//! The loop around the steps: events, periodic and final evaluation of the evaluated model,
//! the split files and the final checkpoint.

use std::fs::File;
use std::io::Write;
use std::time::Instant;

use frnet::checkpoint::{save_checkpoint, CheckpointMeta};
use frnet::eval::{evaluate, EvalReport, Predictor};
use frnet::train::test_interp_for;

use super::{step::StepOut, Engine, Event, MeanTeacher, Outcome};
use crate::SemiError;

fn file_err(path: &std::path::Path) -> impl Fn(String) -> SemiError + '_ {
    move |what| SemiError::File { path: path.to_path_buf(), what }
}

impl MeanTeacher {
    fn emit(&mut self, obs: &mut dyn FnMut(&Event), event: Event) -> Result<(), SemiError> {
        if let Some(f) = &mut self.events {
            let line = serde_json::to_string(&event).expect("events serialise");
            let path = self.cfg.train.output.join("events.jsonl");
            writeln!(f, "{line}").and_then(|_| f.flush()).map_err(|e| file_err(&path)(e.to_string()))?;
        }
        obs(&event);
        Ok(())
    }

    /// One optimiser step of whichever engine trains.
    fn step_once(&mut self, lr: f64) -> Result<StepOut, SemiError> {
        let step = self.step;
        match &mut self.engine {
            Engine::Supervised(t) => {
                let batch = t.batch_for_step(step)?;
                let (parts, grad_norm) = t.train_step(&batch)?;
                let (loss, sup) = (parts.total, parts.total);
                Ok(StepOut {
                    loss,
                    sup,
                    mix: 0.0,
                    consistency: 0.0,
                    pseudo_kept: 0.0,
                    teacher_confidence: 0.0,
                    grad_norm,
                })
            }
            Engine::Semi(s) => s.train_step(step, lr),
        }
    }

    /// Scores the whole validation split with the evaluated model (test-time RI as the
    /// supervised Trainer's validation).
    pub fn evaluate(&self) -> Result<EvalReport, SemiError> {
        let c = &self.cfg.train;
        let interp = c
            .augment
            .range_interp
            .then(|| test_interp_for(&c.augment, c.data.dataset, self.model_cfg.ignore_index));
        let p = Predictor { model: &self.eval_model, eval: c.eval, interp, device: self.device.clone() };
        evaluate(&p, &self.val, |_| {})
            .map_err(|what| SemiError::Step { step: self.step, what: format!("validation: {what}") })
    }

    fn eval_event(&mut self, obs: &mut dyn FnMut(&Event)) -> Result<(EvalReport, f64), SemiError> {
        let report = self.evaluate()?;
        let map = self.cfg.train.data.dataset.label_map();
        let names = map.class_names();
        let r = report.report(&names);
        let ev = Event::Eval {
            step: self.step,
            miou: r.miou_present,
            miou_sk_api: r.miou_sk_api,
            overall_acc: r.overall_acc,
            seconds: report.seconds,
        };
        self.emit(obs, ev)?;
        Ok((report, r.miou_present))
    }

    /// Trains to the configured step count, validating every `loop.val_every` steps, and
    /// evaluates the final model on the validation split.
    pub fn run(&mut self, obs: &mut dyn FnMut(&Event)) -> Result<Outcome, SemiError> {
        let start = Instant::now();
        let out = self.cfg.train.output.clone();
        std::fs::create_dir_all(&out).map_err(|e| file_err(&out)(e.to_string()))?;
        let text =
            toml::to_string_pretty(&self.cfg).map_err(|e| SemiError::Config(format!("config: {e}")))?;
        let cfg_path = out.join("config.toml");
        frnet::data::io::atomic_write(&cfg_path, text.as_bytes())
            .map_err(|e| file_err(&cfg_path)(e.to_string()))?;
        if !self.split_read {
            self.split.write(&self.split_dir, &self.train)?;
        }
        let events = out.join("events.jsonl");
        self.events = Some(File::create(&events).map_err(|e| file_err(&events)(e.to_string()))?);
        let start_event = Event::Start {
            steps: self.cfg.train.train.steps,
            labeled: self.split.labeled.len(),
            unlabeled: self.split.unlabeled.len(),
            parameters: frnet::params::count_parameters(self.student_vars()).total,
            mixer: self.cfg.semi.mixer.name(),
        };
        self.emit(obs, start_event)?;
        let total = self.cfg.train.train.steps;
        let (log, val_every) = (self.cfg.train.train.log_every.max(1), self.cfg.train.train.val_every);
        while self.step < total {
            let t0 = Instant::now();
            let lr = self.schedule.lr_at(self.step);
            let r = self.step_once(lr)?;
            self.step += 1;
            let s = self.step;
            if s.is_multiple_of(log) || s == total || s == 1 {
                let ev = Event::Step {
                    step: s,
                    lr,
                    loss: r.loss,
                    sup: r.sup,
                    mix: r.mix,
                    consistency: r.consistency,
                    pseudo_kept: r.pseudo_kept,
                    teacher_confidence: r.teacher_confidence,
                    grad_norm: r.grad_norm,
                    step_s: t0.elapsed().as_secs_f64(),
                };
                self.emit(obs, ev)?;
            }
            if val_every > 0 && s.is_multiple_of(val_every) && s < total {
                self.eval_event(obs)?;
            }
        }
        let (report, miou) = self.eval_event(obs)?;
        let dir = out.join("checkpoints").join("final");
        let meta = CheckpointMeta {
            step: self.step,
            total_steps: total,
            best_metric: Some(miou),
            metric_name: "miou_present".into(),
            extra: serde_json::json!({ "model": if matches!(self.engine, Engine::Semi(_)) { "teacher" } else { "student" } }),
        };
        let optimizer = match &self.engine {
            Engine::Supervised(t) => Some(&t.optimizer),
            Engine::Semi(_) => None,
        };
        save_checkpoint(&dir, self.eval_vars(), &self.model_cfg, optimizer, &meta)
            .map_err(|e| file_err(&dir)(e.to_string()))?;
        let elapsed_s = start.elapsed().as_secs_f64();
        self.emit(obs, Event::Summary { steps: self.step, elapsed_s })?;
        self.events = None;
        Ok(Outcome { steps: self.step, report, elapsed_s })
    }
}
