//! The `[sonar]` configuration: what parses, what the defaults are, and every validation error
//! with the key path it names.

use umbrad::sonar::config::SonarConfig;
use umbrad::sonar::{ObstacleConfig, SequencingMode};

/// The robot: four LV sensors chained behind a bridge.
const CHAINED: &str = include_str!("data/sonar/bumper.toml");

/// Two LV sensors free-running on their own ports.
const FREE: &str = r#"
sequencing = "free_running"
cycle_ms = 100

[footprint]
length_m = 0.6
width_m = 0.4

[[sensors]]
id = 0
name = "left"
model = "lv_maxsonar_ez"
port = "/dev/umbra/sonar-left"
mount = { x_m = 0.3, y_m = 0.1, yaw_deg = 45.0, beam_width_deg = 30.0 }

[[sensors]]
id = 1
name = "right"
model = "lv_maxsonar_ez"
port = "/dev/umbra/sonar-right"
mount = { x_m = 0.3, y_m = -0.1, yaw_deg = -45.0, beam_width_deg = 30.0 }
"#;

fn parse(text: &str) -> SonarConfig {
    toml::from_str(text).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// The key path and message `validate` gives for `text`.
fn error(text: &str) -> (String, String) {
    match parse(text).validate() {
        Ok(()) => panic!("valid, expected an error:\n{text}"),
        Err(e) => (e.key_path(), e.message),
    }
}

fn assert_error(text: &str, key: &str, fragment: &str) {
    let (k, message) = error(text);
    assert_eq!(k, key, "{message}");
    assert!(
        message.contains(fragment),
        "`{message}` does not say `{fragment}`"
    );
}

#[test]
fn both_references_are_valid_with_the_documented_defaults() {
    let mut c = parse(CHAINED);
    assert_eq!(c.validate(), Ok(()));
    assert_eq!(c.sequencing, SequencingMode::Commanded);
    assert_eq!(
        (c.cycle_ms, c.reconnect_min_s, c.reconnect_max_s),
        (250, 0.25, 5.0)
    );
    let bridge = c.bridge.as_ref().unwrap();
    assert_eq!(
        (bridge.name.as_str(), bridge.baud),
        ("sonar-bridge", 115_200)
    );
    assert!(c.models.is_empty());
    assert_eq!(
        c.obstacle,
        ObstacleConfig {
            stop_m: 0.35,
            caution_m: 1.0,
            stale_ms: 600,
            median_len: 3,
            centre_half_width_deg: 20.0,
            stuck_cycles: 50,
        }
    );
    assert_eq!(parse(FREE).validate(), Ok(()));
    // The default sequencing is the chain.
    let text = CHAINED.replace("sequencing = \"commanded\"", "");
    assert_eq!(parse(&text).sequencing, SequencingMode::Commanded);
}

#[test]
fn serialized_config_parses_back_equal() {
    let c = parse(CHAINED);
    let text = toml::to_string(&c).unwrap();
    assert_eq!(parse(&text), c);
}

#[test]
fn unknown_keys_and_values_do_not_parse() {
    for bad in [
        CHAINED.replace("[footprint]", "[footprint]\nheight_m = 0.3"),
        CHAINED.replace("sequencing = \"commanded\"", "sequencing = \"chained\""),
        CHAINED.replace("sequencing = \"commanded\"", "mode = \"commanded\""),
        format!("{CHAINED}\n[obstacle]\nstop = 0.2\n"),
        format!(
            "{CHAINED}\n[models.x]\nunit = \"ft\"\nmin_range = 1\nmax_range = 2\nperiod_ms = 1\n"
        ),
        CHAINED.replace("yaw_deg = 45.0,", "yaw_deg = 45.0, tilt_deg = 3.0,"),
        CHAINED.replace("id = 0\n", "id = -1\n"),
    ] {
        assert!(toml::from_str::<SonarConfig>(&bad).is_err(), "{bad}");
    }
}

#[test]
fn sensor_id_used_twice() {
    let text = CHAINED.replacen("id = 3", "id = 1", 1);
    assert_error(&text, "sensors.3.id", "already used by sensors.1");
}

#[test]
fn sensor_ids_must_be_zero_to_n() {
    let text = CHAINED.replacen("id = 3", "id = 5", 1);
    assert_error(&text, "sensors.3.id", "0 to 3");
}

#[test]
fn too_many_or_no_sensors() {
    let mut text = CHAINED.to_string();
    for id in 4..9 {
        text.push_str(&format!(
            "\n[[sensors]]\nid = {id}\nname = \"s{id}\"\nmodel = \"lv_maxsonar_ez\"\nmount = {{ x_m = 0.3, y_m = 0.0, yaw_deg = 0.0, beam_width_deg = 30.0 }}\n"
        ));
    }
    assert_error(&text, "sensors", "1 to 8 sensors, got 9");
    let mut c = parse(CHAINED);
    c.sensors.clear();
    assert_eq!(
        c.validate().map_err(|e| e.key_path()),
        Err("sensors".to_string())
    );
}

#[test]
fn names_are_short_and_unique() {
    let text = CHAINED.replacen("\"inner-right\"", "\"inner-left\"", 1);
    assert_error(&text, "sensors.2.name", "already the name of sensors.1");
    let text = CHAINED.replacen("\"inner-right\"", "\"\"", 1);
    assert_error(&text, "sensors.2.name", "1 to 31 bytes");
    let long = format!("\"{}\"", "x".repeat(32));
    let text = CHAINED.replacen("\"inner-right\"", &long, 1);
    assert_error(&text, "sensors.2.name", "1 to 31 bytes");
}

#[test]
fn unknown_model() {
    let text = CHAINED.replacen("\"lv_maxsonar_ez\"", "\"mb1240\"", 1);
    assert_error(&text, "sensors.0.model", "unknown model `mb1240`");
}

#[test]
fn a_configured_model_is_checked_and_usable() {
    let text = format!(
        "{}\n[models.xl_ez]\nunit = \"cm\"\nserial_digits = 3\npulse_us_per_unit = 58.0\nmin_range = 20\nmax_range = 765\nperiod_ms = 100\n",
        CHAINED.replacen("\"lv_maxsonar_ez\"", "\"xl_ez\"", 1)
    );
    let mut c = parse(&text);
    assert_eq!(c.validate(), Ok(()));
    assert_eq!(c.sensor_specs()[0].model.min_range, 20.0);
    let bad = text.replace("max_range = 765", "max_range = 1765");
    assert_error(
        &bad,
        "models.xl_ez.max_reading",
        "does not fit in 3 serial digits",
    );
    let bad = text.replace("period_ms = 100", "period_ms = 0");
    assert_error(&bad, "models.xl_ez.period_ms", "1 to 1000 ms");
}

#[test]
fn mount_outside_the_robot() {
    let text = CHAINED.replacen("x_m = 0.3, y_m = 0.1,", "x_m = 0.45, y_m = 0.1,", 1);
    assert_error(&text, "sensors.0.mount.x_m", "outside the robot");
    let text = CHAINED.replacen("x_m = 0.3, y_m = 0.1,", "x_m = 0.3, y_m = 0.25,", 1);
    assert_error(&text, "sensors.0.mount.y_m", "outside the robot");
    // On the edge is inside.
    let text = CHAINED.replacen("x_m = 0.3, y_m = 0.1,", "x_m = 0.3, y_m = 0.2,", 1);
    assert_eq!(parse(&text).validate(), Ok(()));
    let text = CHAINED.replacen("yaw_deg = 45.0", "yaw_deg = 270.0", 1);
    assert_error(&text, "sensors.0.mount.yaw_deg", "-180 to 180");
    let text = CHAINED.replacen("beam_width_deg = 30.0", "beam_width_deg = 0.0", 1);
    assert_error(&text, "sensors.0.mount.beam_width_deg", "more than 0");
}

#[test]
fn footprint_must_be_a_real_size() {
    let text = CHAINED.replace("length_m = 0.6", "length_m = 0.0");
    assert_error(&text, "footprint.length_m", "> 0");
    let text = CHAINED.replace("width_m = 0.4", "width_m = nan");
    assert_error(&text, "footprint.width_m", "> 0");
}

#[test]
fn stop_distance_larger_than_caution() {
    let text = format!("{CHAINED}\n[obstacle]\nstop_m = 1.2\ncaution_m = 1.0\n");
    assert_error(&text, "obstacle.caution_m", "more than stop_m");
}

#[test]
fn obstacle_values_are_checked() {
    for (line, key) in [
        ("stop_m = -0.1", "obstacle.stop_m"),
        ("median_len = 2", "obstacle.median_len"),
        ("median_len = 0", "obstacle.median_len"),
        ("stale_ms = 0", "obstacle.stale_ms"),
        (
            "centre_half_width_deg = 95.0",
            "obstacle.centre_half_width_deg",
        ),
        ("stuck_cycles = 1", "obstacle.stuck_cycles"),
    ] {
        let text = format!("{CHAINED}\n[obstacle]\n{line}\n");
        assert_eq!(error(&text).0, key, "{line}");
    }
    let text = format!("{CHAINED}\n[obstacle]\nstale_ms = 200\n");
    assert_error(&text, "obstacle.stale_ms", "at least cycle_ms");
}

#[test]
fn chained_mode_without_a_bridge() {
    let text = CHAINED.replace("[bridge]\nport = \"/dev/umbra/sonar-bridge\"\n", "");
    assert_error(&text, "sequencing", "needs a [sonar.bridge]");
    let text = text.replace("\"commanded\"", "\"constant_loop\"");
    assert_error(&text, "sequencing", "needs a [sonar.bridge]");
}

#[test]
fn bridge_values_are_checked() {
    let text = CHAINED.replace(
        "port = \"/dev/umbra/sonar-bridge\"",
        "port = \"/dev/umbra/sonar-bridge\"\nbaud = 12345",
    );
    assert_error(&text, "bridge.baud", "not a serial baud rate");
    let text = CHAINED.replace("port = \"/dev/umbra/sonar-bridge\"", "port = \"\"");
    assert_error(&text, "bridge.port", "must not be empty");
}

#[test]
fn chained_sensors_have_no_port_and_need_a_pulse_output() {
    let text = CHAINED.replacen(
        "name = \"outer-left\"",
        "name = \"outer-left\"\nport = \"/dev/ttyUSB3\"",
        1,
    );
    assert_error(&text, "sensors.0.port", "remove `port`");
    let text = format!(
        "{}\n[models.serial_only]\nunit = \"in\"\nserial_digits = 3\nmin_range = 6\nmax_range = 254\nperiod_ms = 49\n",
        CHAINED.replacen("\"lv_maxsonar_ez\"", "\"serial_only\"", 1)
    );
    assert_error(&text, "sensors.0.model", "no pulse-width output");
}

#[test]
fn free_running_sensors_need_a_port_and_a_serial_output() {
    let text = FREE.replacen("port = \"/dev/umbra/sonar-left\"\n", "", 1);
    assert_error(&text, "sensors.0.port", "missing key `port`");
    let text = FREE.replacen("\"lv_maxsonar_ez\"", "\"hc_sr04\"", 1);
    assert_error(&text, "sensors.0.model", "no serial output");
    let text = format!("{FREE}\n[bridge]\nport = \"/dev/umbra/sonar-bridge\"\n");
    assert_error(&text, "bridge", "remove [sonar.bridge]");
}

#[test]
fn chained_cycle_shorter_than_the_chain() {
    let text = CHAINED.replace(
        "sequencing = \"commanded\"",
        "sequencing = \"commanded\"\ncycle_ms = 150",
    );
    assert_error(&text, "cycle_ms", "shorter than one chain cycle (196 ms");
    let text = CHAINED.replace(
        "sequencing = \"commanded\"",
        "sequencing = \"commanded\"\ncycle_ms = 0",
    );
    assert_error(&text, "cycle_ms", "1 to 10000 ms");
}

#[test]
fn reconnect_delays_are_checked() {
    let text = CHAINED.replace(
        "sequencing = \"commanded\"",
        "sequencing = \"commanded\"\nreconnect_min_s = 0.0",
    );
    assert_error(&text, "reconnect_min_s", "> 0");
    let text = CHAINED.replace(
        "sequencing = \"commanded\"",
        "sequencing = \"commanded\"\nreconnect_max_s = 0.1",
    );
    assert_error(&text, "reconnect_max_s", "at least reconnect_min_s");
}
