use bridging::env::target_trajectory;
use bridging::geometry::Rect;
use bridging::oracle::{link_feasible, Verdict};
use bridging::rng::derive_seed;
use bridging::TaskConfig;
fn main() {
    let cfg = TaskConfig::paper(3);
    for i in 0..100 {
        let tr = target_trajectory(&cfg, derive_seed(0, i, 0));
        for t in 1..=100 {
            let boxes: Vec<Rect> = cfg.agent_starts.iter().map(|&s| Rect::around_clipped(s, t as f64 * cfg.step)).collect();
            let v = link_feasible(tr[t][0], tr[t][1], &boxes, cfg.comm_range);
            if v == Verdict::Undecided {
                println!("scenario {i} t {t}: T1 {:?} T2 {:?} boxes {:?}", tr[t][0], tr[t][1], boxes);
                for rr in [0.2499, 0.24999, 0.249999, 0.25, 0.250001, 0.25001, 0.2501] {
                    println!("  r={rr}: {:?}", link_feasible(tr[t][0], tr[t][1], &boxes, rr));
                }
            }
        }
    }
}
#[allow(dead_code)]
fn probe() {}
