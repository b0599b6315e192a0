//! Which channel is the setpoint of which, by name: `ATT.DesRoll` of `ATT.Roll`,
//! `vehicle_attitude_setpoint.roll_body` of `vehicle_attitude.roll`, `roll_cmd` of `roll`.
//! The readers use it to put a heading setpoint on its attitude's turn, the identification
//! to pair an output with its setpoint (the trivial model and the tracking structures).

/// Suffixes that mark a setpoint field (`roll_cmd`, `roll_body`, `q_d`), longest first.
const FIELD_SUFFIXES: [&str; 7] = ["_setpoint", "_target", "_body", "_cmd", "_ref", "_sp", "_d"];
/// Prefixes that mark a setpoint field, matched without regard to case (`des_roll`).
const FIELD_PREFIXES: [&str; 2] = ["des_", "target_"];
/// Suffixes that mark a setpoint topic (`vehicle_attitude_setpoint`, `ATTITUDE_TARGET`).
const TOPIC_SUFFIXES: [&str; 5] = ["_setpoint", "_target", "_cmd", "_ref", "_sp"];
/// (setpoint topic, measured topic, [(setpoint field, measured field)]).
type TopicForm = (
    &'static str,
    &'static str,
    &'static [(&'static str, &'static str)],
);

/// Topic forms the generic markers do not cover, as the attitude preset pairs them:
/// (setpoint topic, measured topic, [(setpoint field, measured field)]), lower case.
const TOPIC_FORMS: [TopicForm; 1] = [(
    "nav_controller_output",
    "attitude",
    &[
        ("nav_roll", "roll"),
        ("nav_pitch", "pitch"),
        ("nav_bearing", "yaw"),
    ],
)];

/// `text` without one of `suffixes` (case-insensitive), if it ends in one and something is left.
fn strip_suffix<'a>(text: &'a str, suffixes: &[&str]) -> Option<&'a str> {
    let lower = text.to_ascii_lowercase();
    suffixes.iter().find_map(|s| {
        (lower.len() > s.len() && lower.ends_with(s)).then(|| &text[..text.len() - s.len()])
    })
}

/// `field` without a setpoint prefix: `des_`/`target_` in any case, or `Des` followed by an
/// upper-case letter (`DesRoll`; not `design`).
fn strip_prefix(field: &str) -> Option<&str> {
    let lower = field.to_ascii_lowercase();
    if let Some(p) = FIELD_PREFIXES
        .iter()
        .find(|p| lower.len() > p.len() && lower.starts_with(*p))
    {
        return Some(&field[p.len()..]);
    }
    let rest = field.strip_prefix("Des")?;
    rest.starts_with(|c: char| c.is_ascii_uppercase())
        .then_some(rest)
}

/// `field` with every setpoint marker removed; `None` when it carries none.
fn strip_field(field: &str) -> Option<&str> {
    let mut f = field;
    let mut stripped = false;
    while let Some(next) = strip_prefix(f).or_else(|| strip_suffix(f, &FIELD_SUFFIXES)) {
        f = next;
        stripped = true;
    }
    stripped.then_some(f)
}

/// The name (lower case) of the quantity the channel `input` is the setpoint of, or `None`
/// when its name carries no setpoint marker. The rule, applied to the topic (before the first
/// `.`) and the field (after it, or the whole name without a topic):
///
/// - a topic loses one suffix `_setpoint`, `_target`, `_cmd`, `_ref` or `_sp`
///   (`vehicle_attitude_setpoint` → `vehicle_attitude`, `ATTITUDE_TARGET` → `ATTITUDE`);
/// - a field loses every prefix `des_`, `target_` (any case) or `Des` before an upper-case
///   letter (`DesRoll` → `Roll`), and every suffix `_setpoint`, `_target`, `_body`, `_cmd`,
///   `_ref`, `_sp`, `_d` (`roll_body` → `roll`, `roll_cmd` → `roll`);
/// - the topic forms of [`TOPIC_FORMS`]: `NAV_CONTROLLER_OUTPUT.nav_roll`/`nav_pitch`/
///   `nav_bearing` → `attitude.roll`/`pitch`/`yaw` (the tlog preset's fallback pairs);
/// - at least one marker must go (so the affine pseudo-input `1` of the identification never
///   pairs).
pub fn setpoint_of(input: &str) -> Option<String> {
    if input.is_empty() {
        return None;
    }
    let (topic, field) = match super::log::split_channel(input) {
        Some((t, f)) => (Some(t), f),
        None => (None, input),
    };
    if let Some(t) = topic {
        let (lt, lf) = (t.to_ascii_lowercase(), field.to_ascii_lowercase());
        for (from, to, fields) in TOPIC_FORMS {
            if lt == from {
                if let Some((_, f)) = fields.iter().find(|(a, _)| *a == lf) {
                    return Some(format!("{to}.{f}"));
                }
            }
        }
    }
    let new_topic = topic.map(|t| strip_suffix(t, &TOPIC_SUFFIXES).ok_or(t));
    let new_field = strip_field(field);
    let topic_marked = matches!(new_topic, Some(Ok(_)));
    if !topic_marked && new_field.is_none() {
        return None;
    }
    let field = new_field.unwrap_or(field).to_ascii_lowercase();
    Some(match new_topic {
        Some(t) => format!("{}.{field}", t.unwrap_or_else(|t| t).to_ascii_lowercase()),
        None => field,
    })
}

/// True when channel `input` is the setpoint of channel `output`: [`setpoint_of`]`(input)`
/// equals `output`, ignoring case.
pub fn pairs(input: &str, output: &str) -> bool {
    setpoint_of(input).is_some_and(|s| s == output.to_ascii_lowercase())
}

/// The first of `inputs` that [`pairs`] with `output`.
pub fn paired_input<'a>(output: &str, inputs: &[&'a str]) -> Option<&'a str> {
    inputs.iter().copied().find(|i| pairs(i, output))
}
