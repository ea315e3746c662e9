//! Results of a run: `eval_info.json` in LeRobot's shape (`per_task` as a list of
//! `{task_group, task_id, metrics}`, `per_group`, `overall` with `pc_success`, `n_episodes`,
//! `eval_s`, `eval_ep_s`, `video_paths`), with our GCS/SR counts beside LeRobot's keys in every
//! block, every episode, and the paper's table in markdown.
//!
//! The reward is SimplerEnv's sparse one: 1 on each step whose `success` flag is set, so an
//! episode's `max_reward` says whether it ever succeeded and SR (the last step's flag) stays ours.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use st_sim::Task;

/// The `task_group` of every task: SimplerEnv's Bridge (WidowX) tasks.
pub const TASK_GROUP: &str = "simpler_bridge";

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
    /// Steps whose `success` flag was set (the episode's summed sparse reward).
    #[serde(default)]
    pub success_steps: usize,
    /// Wall-clock seconds the episode took.
    pub wall_s: f64,
    /// The episode's video, relative to the run folder, when one was written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<String>,
}

impl EpisodeResult {
    /// The episode's summed sparse reward (its success steps).
    fn sum_reward(&self) -> f64 {
        self.success_steps as f64
    }

    /// The episode's largest step reward: 1 when it succeeded at any step.
    fn max_reward(&self) -> f64 {
        f64::from(u8::from(self.success_steps > 0))
    }
}

/// Rates over a set of episodes: ours (GCS/SR as fractions with their counts) and LeRobot's.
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
    pub pc_success: f64,
    /// LeRobot's key: the mean summed reward of an episode.
    pub avg_sum_reward: f64,
    /// LeRobot's key: the mean of the episodes' largest step reward.
    pub avg_max_reward: f64,
    /// LeRobot's key: wall-clock seconds of the episodes, summed (parallel episodes overlap).
    pub eval_s: f64,
    /// LeRobot's key: wall-clock seconds per episode.
    pub eval_ep_s: f64,
    /// LeRobot's key: the episodes' videos, relative to the run folder.
    pub video_paths: Vec<String>,
}

impl Rates {
    fn of<'a>(eps: impl Iterator<Item = &'a EpisodeResult>) -> Self {
        let (mut n, mut g, mut s, mut wall) = (0usize, 0usize, 0usize, 0f64);
        let (mut sum_reward, mut max_reward) = (0f64, 0f64);
        let mut video_paths = Vec::new();
        for e in eps {
            n += 1;
            g += usize::from(e.gcs);
            s += usize::from(e.sr);
            wall += e.wall_s;
            sum_reward += e.sum_reward();
            max_reward += e.max_reward();
            video_paths.extend(e.video.clone());
        }
        let mean = |v: f64| if n == 0 { 0.0 } else { v / n as f64 };
        Self {
            gcs: mean(g as f64),
            sr: mean(s as f64),
            n_episodes: n,
            n_grasped: g,
            n_success: s,
            pc_success: 100.0 * mean(s as f64),
            avg_sum_reward: mean(sum_reward),
            avg_max_reward: mean(max_reward),
            eval_s: wall,
            eval_ep_s: mean(wall),
            video_paths,
        }
    }
}

/// LeRobot's per-episode lists of one task, in episode order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskMetrics {
    /// Each episode's summed reward.
    pub sum_rewards: Vec<f64>,
    /// Each episode's largest step reward.
    pub max_rewards: Vec<f64>,
    /// Each episode's success (SR: the last step's flag).
    pub successes: Vec<bool>,
    /// The episodes' videos, relative to the run folder.
    pub video_paths: Vec<String>,
}

/// One entry of `per_task`: LeRobot's `task_group`, `task_id` and `metrics`, the task's alias and
/// its rates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskRates {
    /// Always [`TASK_GROUP`].
    pub task_group: String,
    /// The task's index in the paper's order (spoon 0, carrot 1, stack 2, eggplant 3).
    pub task_id: usize,
    /// Task alias.
    pub task: String,
    /// The task's rates.
    #[serde(flatten)]
    pub rates: Rates,
    /// LeRobot's per-episode lists.
    pub metrics: TaskMetrics,
}

/// The content of `eval_info.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalInfo {
    /// The policy and its settings, as given to the run.
    pub run: serde_json::Value,
    /// One entry per task that ran, in the paper's task order.
    pub per_task: Vec<TaskRates>,
    /// Rates per task group (LeRobot's key; here the one group [`TASK_GROUP`]).
    pub per_group: BTreeMap<String, Rates>,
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
        let per_task: Vec<TaskRates> = Task::ALL
            .into_iter()
            .enumerate()
            .filter_map(|(task_id, t)| {
                let eps: Vec<&EpisodeResult> =
                    episodes.iter().filter(|e| e.task == t.alias()).collect();
                (!eps.is_empty()).then(|| TaskRates {
                    task_group: TASK_GROUP.to_string(),
                    task_id,
                    task: t.alias().to_string(),
                    rates: Rates::of(eps.iter().copied()),
                    metrics: TaskMetrics {
                        sum_rewards: eps.iter().map(|e| e.sum_reward()).collect(),
                        max_rewards: eps.iter().map(|e| e.max_reward()).collect(),
                        successes: eps.iter().map(|e| e.sr).collect(),
                        video_paths: eps.iter().filter_map(|e| e.video.clone()).collect(),
                    },
                })
            })
            .collect();
        let k = per_task.len().max(1) as f64;
        let mean_over_tasks = [
            per_task.iter().map(|r| r.rates.gcs).sum::<f64>() / k,
            per_task.iter().map(|r| r.rates.sr).sum::<f64>() / k,
        ];
        let overall = Rates::of(episodes.iter());
        Self {
            run,
            per_task,
            per_group: BTreeMap::from([(TASK_GROUP.to_string(), overall.clone())]),
            overall,
            mean_over_tasks,
            episodes,
        }
    }

    /// The rates of `task`, when it ran.
    #[must_use]
    pub fn task(&self, task: Task) -> Option<&Rates> {
        self.per_task
            .iter()
            .find(|r| r.task == task.alias())
            .map(|r| &r.rates)
    }
}

/// The paper's table: one row per method, GCS and SR per task in percent, and their means.
#[must_use]
pub fn results_table(rows: &[(String, &EvalInfo)]) -> String {
    let tasks: Vec<Task> = Task::ALL
        .into_iter()
        .filter(|&t| rows.iter().any(|(_, i)| i.task(t).is_some()))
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
            match info.task(*t) {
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
            // A carrot episode that succeeded before its last step counts in `max_rewards`.
            success_steps: if sr { 3 } else { usize::from(task == "carrot") },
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
        let carrot = info.task(Task::Carrot).unwrap();
        assert_eq!((carrot.gcs, carrot.sr), (1.0, 0.5));
        assert_eq!(info.task(Task::Spoon).unwrap().gcs, 0.5);
        assert!(info.task(Task::Stack).is_none());
        assert_eq!(info.overall.n_success, 2);
        assert_eq!(info.mean_over_tasks, [0.75, 0.5]);
        // LeRobot's keys.
        assert_eq!(info.overall.pc_success, 50.0);
        assert_eq!((info.overall.eval_s, info.overall.eval_ep_s), (6.0, 1.5));
        assert_eq!(carrot.video_paths, ["episodes/carrot_00/episode.gif"]);
        // LeRobot's list: spoon then carrot, its per-episode lists in id order.
        let ids: Vec<(usize, &str)> = info
            .per_task
            .iter()
            .map(|t| (t.task_id, t.task.as_str()))
            .collect();
        assert_eq!(ids, [(0, "spoon"), (1, "carrot")]);
        let m = &info.per_task[1].metrics;
        assert_eq!(m.successes, [true, false]);
        assert_eq!(m.sum_rewards, [3.0, 1.0]);
        assert_eq!(m.max_rewards, [1.0, 1.0]);
        // Spoon: 3 + 0 success steps, one episode with any.
        assert_eq!(info.per_task[0].rates.avg_sum_reward, 1.5);
        assert_eq!(info.per_task[0].rates.avg_max_reward, 0.5);
        assert_eq!(info.per_group[TASK_GROUP], info.overall);
        let v = serde_json::to_value(&info).unwrap();
        assert_eq!(v["per_task"][1]["task_group"], TASK_GROUP);
        assert_eq!(v["per_task"][1]["metrics"]["successes"][0], true);
        assert_eq!(v["per_task"][1]["pc_success"], 50.0);
        assert_eq!(v["overall"]["pc_success"], 50.0);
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
