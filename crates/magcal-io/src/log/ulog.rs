//! PX4 ULog: every magnetometer instance with its device id and times, raw where the log has
//! it. The framing and the message formats are PX4's own parser's (`px4-ulog`); what is ours is
//! which topic holds the magnetometer and how PX4's calibration is undone where only calibrated
//! readings were logged.
//!
//! Sources, in order of preference (the first the log holds is read):
//! 1. `sensor_mag`, one instance per `multi_id`: the driver's raw reading in gauss, with its
//!    `device_id`.
//! 2. `vehicle_magnetometer`: PX4's calibrated field; the calibration `CAL_MAGn_*` (offsets,
//!    scales, off-diagonal terms) whose `CAL_MAGn_ID` is the instance's `device_id` (or, in logs
//!    before that field, `CAL_MAG_PRIME`) is undone from the logged parameters.
//! 3. `sensor_combined.magnetometer_ga` (PX4 before 1.10), undone in the same way.

use std::collections::HashMap;

use px4_ulog::stream_parser::LogParser;
use px4_ulog::stream_parser::model::{DataMessage, FlattenedFieldType, ParameterMessage};

use super::{Log, Selection};
use crate::error::{Error, Result, Setting};
use crate::message;

/// The 7 bytes a ULog file starts with ("ULog", then 0x01 0x12 0x35), before its version byte.
pub const MAGIC: &[u8] = b"ULog\x01\x12\x35";

/// The topics that may hold the magnetometer, in order of preference, with their three fields
/// and whether PX4 applied its calibration to them.
const SOURCES: [(&str, [&str; 3], bool); 3] = [
    ("sensor_mag", ["x", "y", "z"], false),
    ("vehicle_magnetometer", ["magnetometer_ga[0]", "magnetometer_ga[1]", "magnetometer_ga[2]"], true),
    ("sensor_combined", ["magnetometer_ga[0]", "magnetometer_ga[1]", "magnetometer_ga[2]"], true),
];

/// Where one subscription's magnetometer fields lie in its messages (byte offsets).
#[derive(Clone, Copy)]
struct Layout {
    source: usize,
    timestamp: usize,
    xyz: [usize; 3],
    device_id: Option<usize>,
}

/// The readings of one (topic, multi_id).
#[derive(Default)]
struct Instance {
    time_us: Vec<u64>,
    samples: Vec<[f64; 3]>,
    device_id: Option<u32>,
    /// The first message whose reading is not finite, and that reading.
    not_finite: Option<(usize, [f64; 3])>,
}

/// Everything the reader keeps from a ULog file.
#[derive(Default)]
struct Collected {
    layouts: HashMap<u16, Option<Layout>>,
    instances: HashMap<(usize, u8), Instance>,
    parameters: HashMap<String, f64>,
}

impl Collected {
    fn layout(message: &DataMessage) -> Option<Layout> {
        let format = message.flattened_format;
        let source = SOURCES.iter().position(|(topic, ..)| *topic == format.message_name())?;
        let offset = |name: &str, kind| format.get_field_offset(name, kind).ok().map(usize::from);
        let (_, fields, _) = SOURCES[source];
        let xyz = [
            offset(fields[0], FlattenedFieldType::Float)?,
            offset(fields[1], FlattenedFieldType::Float)?,
            offset(fields[2], FlattenedFieldType::Float)?,
        ];
        Some(Layout {
            source,
            timestamp: offset("timestamp", FlattenedFieldType::UInt64)?,
            xyz,
            device_id: offset("device_id", FlattenedFieldType::UInt32),
        })
    }

    fn data(&mut self, message: &DataMessage) {
        let layout = *self.layouts.entry(message.msg_id).or_insert_with(|| Self::layout(message));
        let Some(layout) = layout else { return };
        // The parser checked the message's size against its format, and the offsets lie in it.
        let data = message.data;
        let f32_at = |o: usize| f32::from_le_bytes(data[o..o + 4].try_into().expect("4 bytes")) as f64;
        let instance = self.instances.entry((layout.source, message.multi_id.value())).or_default();
        instance.time_us.push(u64::from_le_bytes(data[layout.timestamp..layout.timestamp + 8].try_into().expect("8")));
        let reading = layout.xyz.map(f32_at);
        if instance.not_finite.is_none() && !reading.iter().all(|v| v.is_finite()) {
            instance.not_finite = Some((instance.samples.len(), reading));
        }
        instance.samples.push(reading);
        if let Some(o) = layout.device_id {
            instance.device_id = Some(u32::from_le_bytes(data[o..o + 4].try_into().expect("4 bytes")));
        }
    }

    fn parameter(&mut self, message: &ParameterMessage) {
        // The last value logged is the one in force (a parameter changed in flight is logged again).
        let (name, value) = match message {
            ParameterMessage::Float(name, v, _) => (name, *v as f64),
            ParameterMessage::Int32(name, v, _) => (name, *v as f64),
        };
        if name.starts_with("CAL_MAG") || name.starts_with("SENS_BOARD_ROT") {
            self.parameters.insert(name.to_string(), value);
        }
    }
}

/// Reads every magnetometer instance of the ULog `bytes` (called `name` in messages), in the
/// order of their `multi_id`. A file cut inside a message is refused, or with `salvage` read to
/// its last whole message and said so.
pub fn read_bytes(bytes: &[u8], name: &str, selection: &Selection) -> Result<Vec<Log>> {
    let mut collected = Collected::default();
    let (ended, cut) = {
        let collected = std::cell::RefCell::new(&mut collected);
        let mut on_data = |m: &DataMessage| collected.borrow_mut().data(m);
        let mut on_parameter = |m: &ParameterMessage| collected.borrow_mut().parameter(m);
        let mut parser = LogParser::default();
        parser.set_data_message_callback(&mut on_data);
        parser.set_parameter_message_callback(&mut on_parameter);
        let ended = parser.consume_bytes(bytes);
        let cut = parser.has_leftover();
        (ended.map_err(|e| format!("{e:?}")), cut)
    };
    let damage = match ended {
        Err(e) => Some(format!("a message is corrupt ({})", e.trim_matches('"'))),
        Ok(()) if cut => Some("the file ends inside a message".to_string()),
        Ok(()) => None,
    };
    let mut salvaged = None;
    if let Some(what) = damage {
        if !selection.salvage {
            return Err(Error::format(
                name,
                message![
                    format!("{what}: expected a whole ULog file; to use the messages before it, give "),
                    Setting::Salvage
                ],
            ));
        }
        salvaged = Some(format!("salvaged: {what}; the messages after it are dropped"));
    }
    instances(collected, name, salvaged)
}

/// The instances of the most preferred source the log holds, their calibration undone where PX4
/// applied it.
fn instances(collected: Collected, name: &str, salvaged: Option<String>) -> Result<Vec<Log>> {
    let Some(source) = (0..SOURCES.len()).find(|s| collected.instances.keys().any(|(k, _)| k == s)) else {
        return Err(Error::format(
            name,
            message!["no magnetometer: expected sensor_mag, vehicle_magnetometer or sensor_combined.magnetometer_ga"],
        ));
    };
    let (topic, fields, calibrated) = SOURCES[source];
    let mut ids: Vec<u8> = collected.instances.keys().filter(|(s, _)| *s == source).map(|(_, id)| *id).collect();
    ids.sort_unstable();
    let mut logs = Vec::with_capacity(ids.len());
    for multi_id in ids {
        let instance = &collected.instances[&(source, multi_id)];
        if let Some((i, reading)) = instance.not_finite {
            return Err(Error::format(
                name,
                message![format!("{topic} {multi_id}: message {} holds {reading:?}: expected finite readings", i + 1)],
            ));
        }
        let mut samples = instance.samples.clone();
        let undone = if calibrated {
            let calibration = px4_calibration(&collected.parameters, instance.device_id)
                .map_err(|why| Error::format(name, message![format!("{topic} {multi_id}: {why}")]))?;
            for s in &mut samples {
                *s = calibration.undo(*s);
            }
            Some(format!(
                "{topic} carries PX4's calibration: CAL_MAG{}'s offsets and scales were undone from the log's parameters",
                calibration.slot
            ))
        } else {
            None
        };
        logs.push(Log {
            samples,
            time_ns: Some(
                instance.time_us.iter().map(|&us| us.saturating_mul(1000).min(i64::MAX as u64) as i64).collect(),
            ),
            declared_rate: None,
            units: Some("G".to_string()),
            columns: fields.map(|f| format!("{topic}.{f}")),
            topic: Some(format!("{topic} {multi_id}")),
            frame_id: None,
            salvaged: salvaged.clone(),
            assumed: undone,
            device_id: instance.device_id,
            instance: Some(u32::from(multi_id)),
        });
    }
    Ok(logs)
}

/// PX4's magnetometer calibration as it applies it: c = S (r − o), S symmetric with the scales
/// on its diagonal and XODIAG, YODIAG, ZODIAG at (0,1), (0,2), (1,2).
struct Px4Calibration {
    slot: usize,
    offset: [f64; 3],
    inverse_scale: [[f64; 3]; 3],
}

impl Px4Calibration {
    /// The raw reading r = S⁻¹ c + o.
    fn undo(&self, c: [f64; 3]) -> [f64; 3] {
        let s = &self.inverse_scale;
        core::array::from_fn(|i| s[i][0] * c[0] + s[i][1] * c[1] + s[i][2] * c[2] + self.offset[i])
    }
}

/// The calibration slot whose `CAL_MAGn_ID` is `device_id` (or, without one, `CAL_MAG_PRIME`),
/// or why none can be undone: no such slot, a rotation other than none, or power compensation.
fn px4_calibration(p: &HashMap<String, f64>, device_id: Option<u32>) -> std::result::Result<Px4Calibration, String> {
    let id = match device_id {
        Some(id) => id as f64,
        None => *p.get("CAL_MAG_PRIME").ok_or(
            "its readings carry PX4's calibration, and neither a device_id nor CAL_MAG_PRIME says which CAL_MAGn was applied",
        )?,
    };
    let slot = (0..4).find(|n| p.get(&format!("CAL_MAG{n}_ID")) == Some(&id)).ok_or_else(|| {
        format!("its readings carry PX4's calibration, and no CAL_MAGn_ID is its device {id}: it cannot be undone")
    })?;
    let get = |key: &str, default: f64| p.get(&format!("CAL_MAG{slot}_{key}")).copied().unwrap_or(default);
    // Rotation −1 (internal) takes the board's rotation, 0 is none; another is a turn of the axes
    // that this reader does not undo.
    let rotation = match get("ROT", 0.0) {
        r if r < 0.0 => p.get("SENS_BOARD_ROT").copied().unwrap_or(0.0),
        r => r,
    };
    if rotation != 0.0 {
        return Err(format!(
            "its readings carry PX4's calibration CAL_MAG{slot} with rotation {rotation}, which this reader cannot undo yet"
        ));
    }
    if p.get("CAL_MAG_COMP_TYP").is_some_and(|&t| t != 0.0) {
        return Err(format!(
            "its readings carry PX4's calibration CAL_MAG{slot} with power compensation, which this reader cannot undo yet"
        ));
    }
    let (xs, ys, zs) = (get("XSCALE", 1.0), get("YSCALE", 1.0), get("ZSCALE", 1.0));
    let (xo, yo, zo) = (get("XODIAG", 0.0), get("YODIAG", 0.0), get("ZODIAG", 0.0));
    let s = [[xs, xo, yo], [xo, ys, zo], [yo, zo, zs]];
    let inverse_scale = invert(&s).ok_or_else(|| format!("CAL_MAG{slot}'s scale matrix is singular"))?;
    Ok(Px4Calibration { slot, offset: [get("XOFF", 0.0), get("YOFF", 0.0), get("ZOFF", 0.0)], inverse_scale })
}

/// The inverse of a 3×3 matrix by its cofactors; `None` when singular.
pub(crate) fn invert(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    (det.is_normal()).then(|| core::array::from_fn(|i| core::array::from_fn(|j| c(j, i) / det)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inverse_undoes_the_matrix() {
        let m = [[1.02, 0.035, -0.09], [0.035, 0.97, -0.25], [-0.09, -0.25, 1.13]];
        let inv = invert(&m).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let p: f64 = (0..3).map(|k| m[i][k] * inv[k][j]).sum();
                assert!((p - f64::from(u8::from(i == j))).abs() < 1e-12);
            }
        }
        assert!(invert(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).is_none());
    }
}
