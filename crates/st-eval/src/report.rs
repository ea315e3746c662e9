//! Results of a run: `eval_info.json` (per task, overall, per episode; GCS/SR as fractions, and
//! LeRobot's `pc_success`, `n_episodes`, `eval_s`, `eval_ep_s`, `video_paths` in each block) and
//! the paper's table in markdown.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use st_sim::Task;

/// One finished episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Task alias (`spoon`, `carrot`, `stack`, `eggplant`).
    pub task: String,
    /// Episode id.
    pub episode_id: usize,
    /// Seed of the episode.
    pub seed: u64,
    /// The source object was grasped at some step.
    pub gcs: bool,
    /// The task succeeded.
    pub sr: bool,
    /// Control steps executed.
    pub steps: usize,
    /// Wall-clock seconds the episode took.
    pub wall_s: f64,
    /// The episode's video, relative to the run folder, when one was written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<String>,
}

/// Rates over a set of episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rates {
    /// Grasp-correct rate (fraction of episodes whose source was grasped).
    pub gcs: f64,
    /// Success rate.
    pub sr: f64,
    /// Episodes counted.
    pub n_episodes: usize,
    /// Episodes with a grasp.
    pub n_grasped: usize,
    /// Successful episodes.
    pub n_success: usize,
    /// LeRobot's key: the success rate in percent.
    #[serde(default)]
    pub pc_success: f64,
    /// LeRobot's key: wall-clock seconds of the episodes, summed (parallel episodes overlap).
    #[serde(default)]
    pub eval_s: f64,
    /// LeRobot's key: wall-clock seconds per episode.
    #[serde(default)]
    pub eval_ep_s: f64,
    /// LeRobot's key: the episodes' videos, relative to the run folder.
    #[serde(default)]
    pub video_paths: Vec<String>,
}

impl Rates {
    fn of<'a>(eps: impl Iterator<Item = &'a EpisodeResult>) -> Self {
        let (mut n, mut g, mut s, mut wall) = (0usize, 0usize, 0usize, 0f64);
        let mut video_paths = Vec::new();
        for e in eps {
            n += 1;
            g += usize::from(e.gcs);
            s += usize::from(e.sr);
            wall += e.wall_s;
            video_paths.extend(e.video.clone());
        }
        let rate = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
        Self {
            gcs: rate(g),
            sr: rate(s),
            n_episodes: n,
            n_grasped: g,
            n_success: s,
            pc_success: 100.0 * rate(s),
            eval_s: wall,
            eval_ep_s: if n == 0 { 0.0 } else { wall / n as f64 },
            video_paths,
        }
    }
}

/// The content of `eval_info.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalInfo {
    /// The policy and its settings, as given to the run.
    pub run: serde_json::Value,
    /// Rates per task alias, in the paper's task order.
    pub per_task: BTreeMap<String, Rates>,
    /// Rates over every episode; `mean_over_tasks` is the paper's average of the per-task rates.
    pub overall: Rates,
    /// The paper's average: the mean of the per-task rates `{gcs, sr}`.
    pub mean_over_tasks: [f64; 2],
    /// Every episode, in task then id order.
    pub episodes: Vec<EpisodeResult>,
}

impl EvalInfo {
    /// Summarises `episodes` of a run described by `run`.
    #[must_use]
    pub fn new(run: serde_json::Value, mut episodes: Vec<EpisodeResult>) -> Self {
        let order = |t: &str| Task::parse(t).map_or(usize::MAX, |t| t as usize);
        episodes.sort_by_key(|e| (order(&e.task), e.episode_id));
        let mut per_task = BTreeMap::new();
        for t in Task::ALL {
            let r = Rates::of(episodes.iter().filter(|e| e.task == t.alias()));
            if r.n_episodes > 0 {
                per_task.insert(t.alias().to_string(), r);
            }
        }
        let k = per_task.len().max(1) as f64;
        let mean_over_tasks = [
            per_task.values().map(|r| r.gcs).sum::<f64>() / k,
            per_task.values().map(|r| r.sr).sum::<f64>() / k,
        ];
        Self {
            run,
            overall: Rates::of(episodes.iter()),
            per_task,
            mean_over_tasks,
            episodes,
        }
    }
}

/// The paper's table: one row per method, GCS and SR per task in percent, and their means.
#[must_use]
pub fn results_table(rows: &[(String, &EvalInfo)]) -> String {
    let tasks: Vec<Task> = Task::ALL
        .into_iter()
        .filter(|t| rows.iter().any(|(_, i)| i.per_task.contains_key(t.alias())))
        .collect();
    let name = |t: Task| match t {
        Task::Spoon => "Spoon",
        Task::Carrot => "Carrot",
        Task::Stack => "Blocks",
        Task::Eggplant => "Eggplant",
    };
    let mut s = String::from("| Method |");
    for t in &tasks {
        s += &format!(" {0} GCS | {0} SR |", name(*t));
    }
    s += " Mean GCS | Mean SR | Episodes |\n|---|";
    s += &"---:|".repeat(2 * tasks.len() + 3);
    s.push('\n');
    let pct = |v: f64| format!("{:.1}", 100.0 * v);
    for (label, info) in rows {
        s += &format!("| {label} |");
        for t in &tasks {
            match info.per_task.get(t.alias()) {
                Some(r) => s += &format!(" {} | {} |", pct(r.gcs), pct(r.sr)),
                None => s += " - | - |",
            }
        }
        s += &format!(
            " {} | {} | {} |\n",
            pct(info.mean_over_tasks[0]),
            pct(info.mean_over_tasks[1]),
            info.overall.n_episodes
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(task: &str, id: usize, gcs: bool, sr: bool) -> EpisodeResult {
        EpisodeResult {
            task: task.into(),
            episode_id: id,
            seed: 0,
            gcs,
            sr,
            steps: 60,
            wall_s: 1.0 + id as f64,
            video: (id == 0).then(|| format!("episodes/{task}_00/episode.gif")),
        }
    }

    #[test]
    fn rates_and_table() {
        let info = EvalInfo::new(
            serde_json::json!({"policy": "x"}),
            vec![
                ep("carrot", 1, true, false),
                ep("spoon", 0, true, true),
                ep("carrot", 0, true, true),
                ep("spoon", 1, false, false),
            ],
        );
        assert_eq!(info.per_task["carrot"].gcs, 1.0);
        assert_eq!(info.per_task["carrot"].sr, 0.5);
        assert_eq!(info.per_task["spoon"].gcs, 0.5);
        assert_eq!(info.overall.n_success, 2);
        assert_eq!(info.mean_over_tasks, [0.75, 0.5]);
        // LeRobot's keys.
        assert_eq!(info.overall.pc_success, 50.0);
        assert_eq!((info.overall.eval_s, info.overall.eval_ep_s), (6.0, 1.5));
        assert_eq!(
            info.per_task["carrot"].video_paths,
            ["episodes/carrot_00/episode.gif"]
        );
        assert_eq!(info.overall.video_paths.len(), 2);
        assert_eq!(info.episodes[0].task, "spoon");
        let t = results_table(&[("ST-VLA".into(), &info)]);
        assert!(
            t.contains("| ST-VLA | 50.0 | 50.0 | 100.0 | 50.0 | 75.0 | 50.0 | 4 |"),
            "{t}"
        );
        assert!(!t.contains("Eggplant"), "{t}");
    }
}
