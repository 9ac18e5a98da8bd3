//! `experiments run FILE --slurm`: the grid as Slurm job arrays, one array task per
//! (cell, seed) (`--task $SLURM_ARRAY_TASK_ID`), and a report job that runs once they have all
//! ended. Tasks that ask for the same resources share one array; the rest is the grid's own
//! resume: a task killed at its time limit continues from its last checkpoint when submitted
//! again, and a finished task is skipped.
//!
//! Pure text: [`scripts`] returns the files, the caller writes them.

use std::collections::HashMap;
use std::path::PathBuf;

use super::config::SlurmSpec;
use super::exec::CellPlan;
use super::plan::{run_dir, Plan};

/// How the tasks call the binary back: absolute paths, so a job runs from any folder.
#[derive(Debug, Clone)]
pub struct Invocation {
    pub exe: PathBuf,
    pub file: PathBuf,
    pub sets: Vec<String>,
    pub out: PathBuf,
    /// Where the jobs start (relative paths in the file, such as a synthetic data cache, resolve
    /// from here).
    pub workdir: PathBuf,
}

/// `'…'` for the shell, with `'` written as `'\''`.
pub fn quote(s: &str) -> String {
    if !s.is_empty() && s.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_./=:,+@%".contains(&b)) {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `0-3,7,9-10` for sbatch's `--array`.
pub fn ranges(tasks: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < tasks.len() {
        let mut j = i;
        while j + 1 < tasks.len() && tasks[j + 1] == tasks[j] + 1 {
            j += 1;
        }
        parts.push(if i == j { tasks[i].to_string() } else { format!("{}-{}", tasks[i], tasks[j]) });
        i = j + 1;
    }
    parts.join(",")
}

/// sbatch's `D-HH:MM:SS`, whole minutes rounded up.
pub fn duration(seconds: f64) -> String {
    let m = (seconds / 60.0).ceil().max(1.0) as u64;
    format!("{}-{:02}:{:02}:00", m / 1440, m / 60 % 24, m % 60)
}

/// The time a task gets when neither flag nor file says: twice its expected time, at least
/// 15 minutes; none for a preset without a measured cost.
fn default_time(plan: &Plan, cell: usize, seed: u64) -> Option<String> {
    let cell = &plan.cells[cell];
    let dir = run_dir(plan.output(), &cell.name, seed);
    let run = [CellPlan { cell, seed, dir: &dir }];
    super::estimate::expected_seconds(&run, true).map(|s| duration((2.0 * s).max(900.0)))
}

/// The files `--slurm` writes into `OUT/slurm/`, by name: `array-G.sbatch` per resource group,
/// `report.sbatch` and `submit.sh`. `flags` win over each cell's `[slurm]`.
pub fn scripts(plan: &Plan, inv: &Invocation, flags: &SlurmSpec) -> Vec<(String, String)> {
    let slurm_dir = inv.out.join("slurm");
    let mut groups: HashMap<SlurmSpec, Vec<usize>> = HashMap::new();
    let mut order = Vec::new();
    for (k, &(cell, seed)) in plan.tasks().iter().enumerate() {
        let file = &plan.cells[cell].cfg.slurm;
        let mut spec = SlurmSpec {
            partition: flags.partition.clone().or_else(|| file.partition.clone()),
            time: flags.time.clone().or_else(|| file.time.clone()),
            cpus: flags.cpus.or(file.cpus),
            mem: flags.mem.clone().or_else(|| file.mem.clone()),
            gpus: flags.gpus.or(file.gpus),
            sbatch: [&file.sbatch[..], &flags.sbatch[..]].concat(),
        };
        if spec.time.is_none() {
            spec.time = default_time(plan, cell, seed);
        }
        if !groups.contains_key(&spec) {
            order.push(spec.clone());
        }
        groups.entry(spec).or_default().push(k);
    }
    let name = job_name(&plan.cells[0].cfg.title);
    let mut command =
        vec![quote(&inv.exe.to_string_lossy()), "run".into(), quote(&inv.file.to_string_lossy())];
    command.extend(["--out".into(), quote(&inv.out.to_string_lossy())]);
    for s in &inv.sets {
        command.extend(["--set".into(), quote(s)]);
    }
    let workdir = quote(&inv.workdir.to_string_lossy());
    let logs = slurm_dir.join("logs");
    let mut files = Vec::new();
    let mut submit = format!(
        "#!/bin/bash\n# {} tasks of {} in {} array job(s), then the report once they have all ended.\n\
         # Submit again after a failure or a time limit: finished tasks are skipped, the others resume.\n\
         set -euo pipefail\ncd \"$(dirname \"$0\")\"\nmkdir -p {}\n",
        plan.tasks().len(),
        quote(&inv.file.to_string_lossy()),
        order.len(),
        quote(&logs.to_string_lossy())
    );
    let mut jobs = Vec::new();
    for (g, spec) in order.iter().enumerate() {
        let tasks = &groups[spec];
        let mut text = format!("#!/bin/bash\n#SBATCH --job-name={name}\n#SBATCH --array={}\n", ranges(tasks));
        let log = logs.join("task-%a.log");
        text.push_str(&format!("#SBATCH --output={}\n", quote(&log.to_string_lossy())));
        for (key, value) in [
            ("partition", spec.partition.clone()),
            ("time", spec.time.clone()),
            ("cpus-per-task", spec.cpus.map(|c| c.to_string())),
            ("mem", spec.mem.clone()),
            ("gpus", spec.gpus.map(|g| g.to_string())),
        ] {
            if let Some(v) = value {
                text.push_str(&format!("#SBATCH --{key}={}\n", quote(&v)));
            }
        }
        for extra in &spec.sbatch {
            text.push_str(&format!("#SBATCH {extra}\n"));
        }
        let threads = spec.cpus.map_or("${SLURM_CPUS_PER_TASK:-1}".to_string(), |c| c.to_string());
        text.push_str(&format!(
            "# Task K is the K-th (cell, seed) of `experiments run {} --dry-run --slurm`.\n\
             set -euo pipefail\ncd {workdir}\nexport RAYON_NUM_THREADS={threads}\n\
             exec {} --task \"$SLURM_ARRAY_TASK_ID\" --quiet\n",
            quote(&inv.file.to_string_lossy()),
            command.join(" ")
        ));
        let file = format!("array-{g}.sbatch");
        submit.push_str(&format!("j{g}=$(sbatch --parsable {file})\nj{g}=${{j{g}%%;*}}\n"));
        jobs.push(format!("$j{g}"));
        files.push((file, text));
    }
    // The report job runs where the tasks do: their partition and extra options (an account,
    // a QOS), none of their CPUs, memory or GPUs.
    let mut report_opts = String::new();
    if let Some(first) = order.first() {
        if let Some(p) = &first.partition {
            report_opts.push_str(&format!("#SBATCH --partition={}\n", quote(p)));
        }
        for extra in &first.sbatch {
            report_opts.push_str(&format!("#SBATCH {extra}\n"));
        }
    }
    let report = format!(
        "#!/bin/bash\n#SBATCH --job-name={name}-report\n#SBATCH --output={}\n#SBATCH --time=0-00:15:00\n{report_opts}\
         # Rebuilds results.jsonl, summary.md, summary.csv and plots/ from every task's result.json.\n\
         set -euo pipefail\ncd {workdir}\nexec {} report {}\n",
        quote(&logs.join("report.log").to_string_lossy()),
        quote(&inv.exe.to_string_lossy()),
        quote(&inv.out.to_string_lossy())
    );
    files.push(("report.sbatch".into(), report));
    submit.push_str(&format!(
        "sbatch --dependency=afterany:{} report.sbatch\necho \"submitted {}\"\n",
        jobs.join(":"),
        jobs.join(" ")
    ));
    files.push(("submit.sh".into(), submit));
    files
}

/// A job name from the grid's title: letters, digits and `-`, at most 40 characters.
fn job_name(title: &str) -> String {
    let mut s: String = title
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '-' })
        .collect::<String>()
        .split('-')
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("-");
    s.truncate(40);
    let s = s.trim_end_matches('-').to_string();
    if s.is_empty() {
        "grid".into()
    } else {
        s
    }
}

/// `--dry-run --slurm`: one line per task, `task K: cell NAME seed S`.
pub fn task_list(plan: &Plan) -> String {
    plan.tasks()
        .iter()
        .enumerate()
        .map(|(k, &(c, s))| format!("task {k:>3}: cell {} ({}) seed {s}\n", plan.cells[c].name, c))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_durations_and_quotes() {
        assert_eq!(ranges(&[0, 1, 2, 3, 7, 9, 10]), "0-3,7,9-10");
        assert_eq!(ranges(&[5]), "5");
        assert_eq!(duration(59.0), "0-00:01:00");
        assert_eq!(duration(2.0 * 3600.0 + 1.0), "0-02:01:00");
        assert_eq!(duration(25.0 * 3600.0), "1-01:00:00");
        assert_eq!(quote("runs/a_b-1.toml"), "runs/a_b-1.toml");
        assert_eq!(quote("variants.row={a={x=1}}"), "'variants.row={a={x=1}}'");
        assert_eq!(quote("it's"), r"'it'\''s'");
        assert_eq!(
            job_name("Ablation of FRNet's components (Tab. 4)"),
            "ablation-of-frnet-s-components-tab-4"
        );
    }
}
