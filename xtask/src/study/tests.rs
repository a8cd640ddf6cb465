//! Study files: parsing, overrides, refusals, and a study's shared curves.

use super::*;

const HEAD: &str = "name = \"t\"\nwhy = \"a test\"\nconfig = \"experiments/sm.toml\"\n";

fn study(variants: &str) -> anyhow::Result<Study> {
    Study::parse(&format!("{HEAD}{variants}"), "test.toml")
}

fn refused(variants: &str) -> String {
    format!("{:#}", study(variants).unwrap_err())
}

#[test]
fn overrides_change_exactly_their_keys() {
    let s = study(
        "seed = 99\n[[variants]]\nname = \"paper\"\nwhy = \"w\"\n[[variants]]\nname = \"trained\"\nwhy = \"w\"\n\"learning.alpha\" = \"trained\"\n\"learning.passes\" = 3\n\"base.step_size\" = 0.5\n",
    )
    .unwrap();
    let (paper, trained) = (&s.variants[0].experiment, &s.variants[1].experiment);
    assert_eq!(paper.seed, 99);
    assert_ne!(trained.learning.alpha, paper.learning.alpha);
    assert_eq!(trained.learning.passes, 3);
    assert_eq!(trained.base.step_size, 0.5);
    let mut undone = (**trained).clone();
    undone.learning.alpha = paper.learning.alpha;
    undone.learning.passes = paper.learning.passes;
    undone.base.step_size = paper.base.step_size;
    assert_eq!(&undone, &**paper);
    // A field of `[pgella]` the base file omits is set, and a misspelt one refused by name.
    let mut text = std::fs::read_to_string(workspace_root().join("experiments/sm.toml")).unwrap();
    text = text.replacen("reinit_tolerance = 1e-12\n", "", 1);
    let dir = std::env::temp_dir().join(format!("pgella-study-field-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("base.toml"), text).unwrap();
    let file = dir.join("s.toml").display().to_string();
    let with = |field: &str| {
        Study::parse(
            &format!("config = \"base.toml\"\n[[variants]]\nname = \"v\"\n\"pgella.{field}\" = 1e-9\n"),
            &file,
        )
    };
    assert_eq!(with("reinit_tolerance").unwrap().variants[0].experiment.pgella.reinit_tolerance, 1e-9);
    let message = format!("{:#}", with("reinit_tolerence").unwrap_err());
    assert!(message.contains("unknown field `reinit_tolerence`"), "{message}");
    std::fs::remove_dir_all(&dir).unwrap();
    // A dotted key written without quotes (a table, to TOML) changes its key, not its table.
    let s = study("[[variants]]\nname = \"v\"\nlearning.passes = 3\npgella.k = 2\n").unwrap();
    let (v, base) =
        (&s.variants[0], ValidExperiment::load(&workspace_root().join("experiments/sm.toml")).unwrap());
    assert_eq!((v.experiment.learning.passes, v.experiment.pgella.k), (3, 2));
    assert_eq!(v.experiment.learning.trajectories, base.learning.trajectories);
    let keys: Vec<&str> = v.overrides.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(keys, ["learning.passes", "pgella.k"]);
    // A table-valued key is still replaced whole where the experiment holds a table there.
    let s =
        study("[[variants]]\nname = \"v\"\n\"pgella.first_visit\" = { random = { scale = 0.5 } }\n").unwrap();
    assert_eq!(s.variants[0].experiment.pgella.first_visit, pgella::FirstVisit::Random { scale: 0.5 });
    // An optional key the base file omits is set all the same.
    let s = study("[[variants]]\nname = \"refit\"\nwhy = \"w\"\n\"evaluation.refit_s\" = true\n").unwrap();
    assert!(s.variants[0].experiment.evaluation.refit_s);
}

#[test]
fn bad_overrides_name_the_file_the_variant_the_key_and_the_value() {
    let v = |body: &str| format!("[[variants]]\nname = \"v\"\nwhy = \"w\"\n{body}\n");
    let cases = [
        ("\"learning.alpha\" = \"learned\"", "key `learning.alpha` = \"learned\""),
        ("\"learning.passes\" = 0", "key `learning.passes` = 0"),
        ("\"learning.passes\" = 1.5", "key `learning.passes` = 1.5"),
        ("\"learning.passes\" = \"3\"", "wrong type"),
        ("\"learning.pass\" = 3", "no key `learning.pass`"),
        ("\"learn.passes\" = 3", "no table `learn`"),
        ("\"evaluation.space\" = \"coefficient\"", "key `evaluation.space` = \"coefficient\""),
        ("\"base.gamma\" = 1.5", "key `base.gamma` = 1.5"),
        ("\"evaluation.controls\" = false", "key `evaluation.controls` = false"),
        ("seed = 3", "key `seed` = 3"),
        ("tasks = 3", "key `tasks` = 3"),
        ("config = \"experiments/cp.toml\"", "`domain`"),
        // An optional key the base file omits is added, and checked as the experiment checks it.
        ("\"evaluation.refit_s\" = 1", "evaluation.refit_s"),
        ("\"evaluation.exact\" = true", "key `evaluation.exact` = true: only `lq`"),
        ("config = \"experiments/none.toml\"", "none.toml"),
    ];
    for (body, expected) in cases {
        let message = refused(&v(body));
        assert!(message.contains("study test.toml"), "{body}: {message}");
        assert!(message.contains("variant `v`"), "{body}: {message}");
        assert!(message.contains(expected), "{body}: expected {expected:?} in {message}");
    }
}

#[test]
fn the_study_itself_is_validated() {
    let base = "[[variants]]\nname = \"v\"\nwhy = \"w\"\n";
    assert!(refused(&format!("{base}[[variants]]\nname = \"v\"\nwhy = \"w\"\n")).contains("two variants"));
    assert!(refused("[[variants]]\nname = \"V W\"\nwhy = \"w\"\n").contains("a name is"));
    assert!(
        refused("[[variants]]\nname = \"v\"\nwhy = \" \"\n")
            .contains("key `why` = \" \": must be a non-empty string")
    );
    // What serde refuses is named with its line and value.
    for (text, expected) in [
        ("[[variants]]\nname = \"v\"\nwhy = 3\n", "why = 3"),
        ("[[variants]]\nwhy = \"w\"\n", "missing field `name`"),
        ("colour = 1\n[[variants]]\nname = \"v\"\n", "unknown field `colour`"),
        ("seed = -1\n[[variants]]\nname = \"v\"\n", "seed = -1"),
        (
            "[dose]\nx = \"learning.trajectories\"\nsize = 1\n[[variants]]\nname = \"v\"\n",
            "unknown field `size`",
        ),
        ("[verdict]\nmargin = 0.1\n[[variants]]\nname = \"v\"\n", "missing field `why`"),
    ] {
        let message = refused(text);
        assert!(message.contains("study test.toml") && message.contains(expected), "{text}: {message}");
    }
    assert!(refused("").contains("at least one [[variants]]"));
    assert!(refused(&format!("seeds = 0\n{base}")).contains("key `seeds` = 0"));
    assert!(refused(&format!("[verdict]\nmargin = -1\nwhy = \"w\"\n{base}")).contains("key `margin` = -1"));
    assert!(refused("[[variants]]\nname = \"shared\"\nwhy = \"w\"\n").contains("choose another name"));
}

/// A study file needs only `config` and named variants: without `name` its file's stem names
/// it, and without `why` its report leaves the reasons out.
#[test]
fn name_and_reasons_are_optional() {
    let text = "config = \"experiments/sm.toml\"\n[[variants]]\nname = \"paper\"\n[[variants]]\nname = \"passes-3\"\n\"learning.passes\" = 3\n";
    let s = Study::parse(text, "/somewhere/my-readings.toml").unwrap();
    assert_eq!(s.name, "my-readings");
    assert!(s.why.is_none() && s.variants.iter().all(|v| v.why.is_none()));
    assert_eq!(s.variants[1].experiment.learning.passes, 3);
    // The outputs name a workspace config relative to the workspace, another one as is.
    assert_eq!(shown(&s.config), "experiments/sm.toml");
    assert_eq!(shown(Path::new("/elsewhere/sm.toml")), "/elsewhere/sm.toml");
    let refused = format!("{:#}", Study::parse(text, "My Readings.toml").unwrap_err());
    assert!(refused.contains("the file's stem names the study"), "{refused}");
    // A config beside the study file, named relative to it.
    let dir = std::env::temp_dir().join(format!("pgella-study-beside-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(workspace_root().join("experiments/sm.toml"), dir.join("mine.toml")).unwrap();
    let beside = "config = \"mine.toml\"\n[[variants]]\nname = \"paper\"\n";
    let file = dir.join("beside.toml").display().to_string();
    assert_eq!(Study::parse(beside, &file).unwrap().config, dir.join("mine.toml"));
    let refused = format!("{:#}", Study::parse(beside, "elsewhere/beside.toml").unwrap_err());
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(refused.contains("key `config`") && refused.contains("mine.toml"), "{refused}");
}

/// The state file of `unit` in `dir`: its body as JSON.
fn unit(dir: &Path, unit: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join(format!("state/{unit}.json"))).unwrap();
    serde_json::from_str(text.split_once('\n').unwrap().1).unwrap()
}

#[test]
fn curves_with_equal_inputs_are_computed_once_per_study_and_match_a_run_alone() {
    let dir = std::env::temp_dir().join(format!("pgella-study-shared-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("study.toml");
    let variants = "seed = 77\n\
        [[variants]]\nname = \"paper\"\nwhy = \"w\"\n\
        [[variants]]\nname = \"passes-2\"\nwhy = \"w\"\n\"learning.passes\" = 2\n\
        [[variants]]\nname = \"step\"\nwhy = \"w\"\n\"base.step_size\" = 0.05\n";
    std::fs::write(&file, format!("{HEAD}{variants}")).unwrap();
    let run_args = crate::cli::RunArgs {
        quick: true,
        seeds: None,
        seed: None,
        threads: None,
        resume: false,
        shard: None,
        merge: false,
    };
    let out = dir.join("out");
    run(&StudyArgs { file: file.clone(), run: run_args, out: Some(out.clone()) }).unwrap();
    let time =
        |variant: &str, name: &str| unit(&out.join(variant), name)["time"]["seconds"].as_f64().unwrap();
    let curve = |variant: &str, name: &str| unit(&out.join(variant), name)["curve"].clone();
    for seed in ["seed0", "seed1"] {
        // Standard eNAC does not see the learning phase, and the bases of 10, 30 and 50%
        // are taken in its first round, which is the paper's: computed once, for `paper`,
        // and taken with their recorded times by `passes-2` (a recomputation would have
        // taken another time).
        for name in ["pg", "pgella_10", "pgella_30", "pgella_50"] {
            let name = format!("{seed}-{name}");
            assert_eq!(time("paper", &name), time("passes-2", &name), "{name}");
            assert_eq!(curve("paper", &name), curve("passes-2", &name), "{name}");
        }
        // The second round changes the final basis and each α(t).
        for name in ["pgella_100", "own_alpha", "random_basis"] {
            let name = format!("{seed}-{name}");
            assert_ne!(curve("paper", &name), curve("passes-2", &name), "{name}");
        }
        // Another step size is another curve, even standard eNAC's.
        let pg = format!("{seed}-pg");
        assert_ne!(curve("paper", &pg), curve("step", &pg), "{pg}");
    }
    // Each of the 7 curves of `paper` and of `step` is computed, and 3 of `passes-2`'s.
    let shared = std::fs::read_dir(out.join(SHARED))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "json"))
        .count();
    assert_eq!(shared, 2 * (7 + 7 + 3));
    // What a variant reports is what it gives alone, byte for byte (but the wall times).
    let study = Study::load(&file).unwrap();
    let alone = dir.join("alone");
    let experiment = study.variants[1].experiment.quick().unwrap();
    run_experiment(&experiment, &alone, crate::experiment::RunOptions::test("alone"), &Progress::new())
        .unwrap();
    for output in ["curves.csv", "curves_by_task.csv", "learned.json"] {
        let read = |d: &Path| std::fs::read(d.join(output)).unwrap();
        assert!(read(&out.join("passes-2")) == read(&alone), "{output}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_committed_studies_are_valid_and_state_why_each_variant_is_there() {
    let dir = workspace_root().join("experiments/studies");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let s = Study::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        assert!(s.variants.len() >= 2, "{}", path.display());
        assert!(
            s.variants.iter().all(|v| v.why.as_ref().is_some_and(|w| w.len() > 20)),
            "{}",
            path.display()
        );
        count += 1;
    }
    assert!(count >= 4, "the four readings studies");
}

/// The committed studies under `results/studies/` were saved in state format v2: every
/// variant's folder still examines as the complete run of its experiment (see
/// `experiment::state`'s test of the domains' runs).
#[test]
fn the_committed_studies_state_is_still_read() {
    for name in ["readings-3cp", "readings-quad"] {
        let file = workspace_root().join(format!("experiments/studies/{name}.toml"));
        let study = Study::load(&file).unwrap();
        for variant in &study.variants {
            let folder = workspace_root().join("results").join("studies").join(name).join(&variant.name);
            // These studies ran with `--seeds`: as many as the folder has seeds' curves of pg.
            let seeds = std::fs::read_dir(folder.join("state"))
                .unwrap()
                .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with("-pg.json"))
                .count();
            let experiment = variant.experiment.clone().with_seeds(seeds).unwrap();
            let found = crate::experiment::earlier::examine(&experiment, &folder);
            assert!(
                matches!(found, Ok(crate::experiment::earlier::Found::Complete { .. })),
                "{}: {found:?}",
                folder.display()
            );
        }
    }
}
