#!/usr/bin/env bash
# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
#
# A private PulseAudio daemon with an 8-channel null sink: the virtual A/D of the real-audio-path tests.
# Installs nothing (scripts/setup.sh apt-installs pulseaudio, pulseaudio-utils, libportaudio2,
# libasound2-plugins). Works as root in a container: the daemon runs in per-user mode (root only gets a
# warning) with its own runtime/state directory and socket, so it never touches a desktop session and
# several instances can run side by side.
#
# Usage: scripts/pulse.sh start [DIR]   start the daemon, load the sink, write DIR/env, print the env lines
#        scripts/pulse.sh stop  [DIR]   stop that daemon
#        scripts/pulse.sh status [DIR]  0 if it answers
# DIR defaults to $DYNARRAY_PULSE_DIR or /tmp/dynarray-pulse-$UID.
# Clients reach it with   export PULSE_SERVER=unix:DIR/native   (DIR/env holds the exports); read the sink
# through PortAudio's ALSA 'pulse' device with PULSE_SOURCE=<sink>.monitor, feed it with
#   pacat --playback --device=<sink> --channels=8 --rate=11025 --format=float32le --channel-map=<map>
# Sink settings: SINK_NAME (dynarray8), SINK_CHANNELS (8), SINK_RATE (11025), SINK_CHANNEL_MAP.
set -euo pipefail

CMD="${1:-}"
DIR="${2:-${DYNARRAY_PULSE_DIR:-/tmp/dynarray-pulse-$(id -u)}}"
SINK_NAME="${SINK_NAME:-dynarray8}"
SINK_CHANNELS="${SINK_CHANNELS:-8}"
SINK_RATE="${SINK_RATE:-11025}"
SINK_CHANNEL_MAP="${SINK_CHANNEL_MAP:-front-left,front-right,rear-left,rear-right,front-center,lfe,side-left,side-right}"
SOCKET="$DIR/native"

client_env() {
  export PULSE_SERVER="unix:$SOCKET"
  # a client must not try to autospawn its own daemon or read a desktop cookie
  export PULSE_RUNTIME_PATH="$DIR/pulse" PULSE_STATE_PATH="$DIR/state" PULSE_COOKIE="$DIR/cookie"
}

answers() { client_env; timeout 5 pactl info >/dev/null 2>&1; }

case "$CMD" in
  start)
    command -v pulseaudio >/dev/null || { echo "pulse.sh: pulseaudio is not installed" >&2; exit 3; }
    command -v pactl >/dev/null || { echo "pulse.sh: pactl (pulseaudio-utils) is not installed" >&2; exit 3; }
    mkdir -p "$DIR/pulse" "$DIR/state" "$DIR/home"
    chmod 700 "$DIR" "$DIR/pulse"
    if answers; then
      echo "pulse.sh: a daemon already answers on $SOCKET" >&2
    else
      rm -f "$SOCKET" "$DIR/pulse/pid"
      # -n: no default.pa (no hardware probing, no D-Bus, no X11); everything we need is loaded here
      HOME="$DIR/home" XDG_RUNTIME_DIR="$DIR" PULSE_RUNTIME_PATH="$DIR/pulse" PULSE_STATE_PATH="$DIR/state" \
        pulseaudio --daemonize=yes -n --exit-idle-time=-1 --disallow-exit=yes --use-pid-file=yes \
          --high-priority=no --realtime=no --log-target="file:$DIR/pulseaudio.log" \
          --load="module-native-protocol-unix auth-anonymous=1 socket=$SOCKET" \
          --load="module-null-sink sink_name=$SINK_NAME channels=$SINK_CHANNELS rate=$SINK_RATE format=float32le channel_map=$SINK_CHANNEL_MAP"
      for _ in $(seq 50); do answers && break; sleep 0.1; done
      answers || { echo "pulse.sh: daemon did not come up; log:" >&2; tail -20 "$DIR/pulseaudio.log" >&2; exit 1; }
    fi
    client_env
    pactl list short sinks | grep -q "^[0-9]*[[:space:]]$SINK_NAME[[:space:]]" \
      || { echo "pulse.sh: sink $SINK_NAME is missing" >&2; exit 1; }
    {
      echo "export PULSE_SERVER=unix:$SOCKET"
      echo "export PULSE_RUNTIME_PATH=$DIR/pulse PULSE_STATE_PATH=$DIR/state PULSE_COOKIE=$DIR/cookie"
      echo "export PULSE_SOURCE=$SINK_NAME.monitor PULSE_SINK=$SINK_NAME"
    } > "$DIR/env"
    cat "$DIR/env"
    ;;
  stop)
    pid=""
    [[ -f "$DIR/pulse/pid" ]] && pid="$(cat "$DIR/pulse/pid" 2>/dev/null || true)"
    if [[ -n "$pid" ]] && kill -0 "$pid" 2>/dev/null; then
      kill "$pid"
      for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
      kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
    fi
    rm -f "$SOCKET" "$DIR/pulse/pid"
    ;;
  status)
    answers
    ;;
  *)
    echo "usage: $0 start|stop|status [DIR]" >&2
    exit 2
    ;;
esac
