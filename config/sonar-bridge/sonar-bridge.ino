// sonar-bridge.ino: reference firmware of umbra's pulse-width bridge, protocol version 1.
//
// Documentation, not built by the project: it shows one way to implement the protocol of
// README.md (beside this file) on an Arduino Uno / Nano class board. It fires a chain of
// LV-MaxSonar-EZ sensors (BW pin high on every sensor, TX of each to RX of the next), times each
// sensor's PW pulse in chain order and prints one checksummed line per pulse.
//
// Commanded loop (CONSTANT_LOOP false): every `T` received runs one chain cycle: the bridge
// prints $SBC, strobes the first sensor's RX and times the pulses. `?` prints the status line.
// Constant loop (CONSTANT_LOOP true): the last sensor's TX is wired back to the first RX
// (through 1 kOhm); the bridge strobes once to start the loop, then only times the pulses, and
// restarts the loop if a sensor times out (a broken chain stops the loop).

#include <Arduino.h>

// ---- Configuration: match config/umbrad.toml ([sonar] and [[sonar.sensors]]) -----------------

const uint8_t PROTOCOL_VERSION = 1;
const uint8_t SENSOR_COUNT = 4;
// PW pin of each sensor, in chain order: index = sensor id (0 is strobed first).
const uint8_t PW_PINS[SENSOR_COUNT] = {2, 3, 4, 5};
// Drives RX of sensor 0.
const uint8_t STROBE_PIN = 7;
const bool CONSTANT_LOOP = false;
const unsigned long BAUD = 115200;
// Longest wait for one sensor's pulse to start and end, µs. An LV's PW pulse lasts at most
// 37.5 ms and starts within one 49 ms period of the previous sensor's.
const unsigned long PULSE_TIMEOUT_US = 100000UL;
// An LV accepts RX commands 250 ms after power-up; its first reading then takes ~100 ms more
// (calibration).
const unsigned long POWER_UP_MS = 350;
// RX must be high for more than 20 µs to command a reading.
const unsigned int STROBE_US = 30;

// ---- Protocol ------------------------------------------------------------------------------

uint32_t cycle = 0;

// Prints `$<payload>*HH\r\n`, HH = XOR of the payload bytes in two uppercase hex digits.
void sendLine(const char *payload) {
  uint8_t sum = 0;
  for (const char *p = payload; *p != '\0'; ++p) {
    sum ^= (uint8_t)*p;
  }
  char tail[6];
  snprintf(tail, sizeof tail, "*%02X\r\n", sum);
  Serial.write('$');
  Serial.print(payload);
  Serial.print(tail);
}

void sendStatus() {
  char buf[16];
  snprintf(buf, sizeof buf, "SBS,%u,%c,%u", (unsigned)PROTOCOL_VERSION,
           CONSTANT_LOOP ? 'L' : 'C', (unsigned)SENSOR_COUNT);
  sendLine(buf);
}

// Pulses RX of sensor 0; in constant loop the pin is then released so that the last sensor's
// TX can drive the loop.
void strobe() {
  pinMode(STROBE_PIN, OUTPUT);
  digitalWrite(STROBE_PIN, HIGH);
  delayMicroseconds(STROBE_US);
  digitalWrite(STROBE_PIN, LOW);
  if (CONSTANT_LOOP) {
    pinMode(STROBE_PIN, INPUT);
  }
}

// Runs (commanded) or follows (constant loop) one chain cycle; returns false if any sensor
// timed out.
bool runCycle() {
  char buf[32];
  snprintf(buf, sizeof buf, "SBC,%lu", (unsigned long)cycle);
  sendLine(buf);
  if (!CONSTANT_LOOP) {
    strobe();
  }
  bool all = true;
  for (uint8_t id = 0; id < SENSOR_COUNT; ++id) {
    // pulseInLong times with micros(), so interrupts (serial output) do not shorten it;
    // plain pulseIn counts loop cycles and would. 0 means no pulse before the timeout.
    unsigned long us = pulseInLong(PW_PINS[id], HIGH, PULSE_TIMEOUT_US);
    if (us == 0) {
      snprintf(buf, sizeof buf, "SB,%lu,%u,T", (unsigned long)cycle, (unsigned)id);
      all = false;
    } else {
      snprintf(buf, sizeof buf, "SB,%lu,%u,%lu", (unsigned long)cycle, (unsigned)id, us);
    }
    sendLine(buf);
  }
  ++cycle;  // wraps at 2^32, as the protocol says
  return all;
}

void setup() {
  for (uint8_t id = 0; id < SENSOR_COUNT; ++id) {
    pinMode(PW_PINS[id], INPUT);
  }
  // Held low, RX keeps sensor 0 from free-running until it is commanded.
  pinMode(STROBE_PIN, OUTPUT);
  digitalWrite(STROBE_PIN, LOW);
  Serial.begin(BAUD);
  delay(POWER_UP_MS);
  sendStatus();
  if (CONSTANT_LOOP) {
    strobe();
  }
}

void loop() {
  // Read every byte waiting: several `T` queued during a cycle make one more cycle, not many.
  bool trigger = false;
  bool status = false;
  while (Serial.available() > 0) {
    int c = Serial.read();
    if (c == 'T') {
      trigger = true;
    } else if (c == '?') {
      status = true;
    }
    // Any other byte (CR, LF, noise) is ignored.
  }
  if (status) {
    sendStatus();
  }
  if (CONSTANT_LOOP) {
    if (!runCycle()) {
      // A timeout means the loop may have stopped: start it again.
      delay(50);
      strobe();
    }
  } else if (trigger) {
    runCycle();
  }
}
