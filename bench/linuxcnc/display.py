#!/usr/bin/python3
"""A headless LinuxCNC "display" for bench/bench_linuxcnc.py.

LinuxCNC starts it as ``display.py -ini FILE``; it runs the program named by the INI's
``[BENCH] PROGRAM`` once: ESTOP_RESET, MACHINE_ON, home all joints (instant homing: the INI's
HOME_SEARCH_VEL = 0), AUTO mode, program_open, AUTO_RUN, then waits until the interpreter is idle
and motion is done, or ``[BENCH] TIMEOUT`` seconds have passed (then it aborts).  It writes
``[BENCH] RESULT`` (JSON: status, operator errors and messages, wall seconds of the run) and
exits; LinuxCNC's own script then shuts everything down.  It runs under the system Python, which
has the linuxcnc module (not the project's virtualenv).
"""

import json
import os
import signal
import sys
import time

import linuxcnc


def main():
    ini_path = sys.argv[sys.argv.index("-ini") + 1]
    ini = linuxcnc.ini(ini_path)
    program = ini.find("BENCH", "PROGRAM")
    timeout = float(ini.find("BENCH", "TIMEOUT") or 600)
    result_path = os.path.join(os.path.dirname(os.path.abspath(ini_path)),
                               ini.find("BENCH", "RESULT") or "result.json")
    out = {"program": program, "status": "error", "errors": [], "messages": []}
    with open(os.path.join(os.path.dirname(result_path), "display.pid"), "w") as f:
        f.write(str(os.getpid()))

    def stop(signum, frame):
        raise SystemExit(f"signal {signum}")
    signal.signal(signal.SIGTERM, stop)
    s = linuxcnc.stat()
    c = linuxcnc.command()
    e = linuxcnc.error_channel()

    def drain():
        while True:
            m = e.poll()
            if not m:
                return
            kind, text = m
            if kind in (linuxcnc.NML_ERROR, linuxcnc.OPERATOR_ERROR):
                out["errors"].append(text)
            else:
                out["messages"].append(text)

    def wait_for(cond, seconds, what):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            s.poll()
            if cond():
                return
            time.sleep(0.01)
        raise TimeoutError(what)

    try:
        # task may still be starting
        wait_for(lambda: s.task_state != 0, 30, "task up")
        c.state(linuxcnc.STATE_ESTOP_RESET); c.wait_complete()
        c.state(linuxcnc.STATE_ON); c.wait_complete()
        wait_for(lambda: s.task_state == linuxcnc.STATE_ON, 10, "machine on")
        c.mode(linuxcnc.MODE_MANUAL); c.wait_complete()
        c.teleop_enable(0); c.wait_complete()
        c.home(-1); c.wait_complete()
        wait_for(lambda: all(s.homed[i] for i in range(s.joints)), 20, "homing")
        c.teleop_enable(1); c.wait_complete()
        c.mode(linuxcnc.MODE_AUTO); c.wait_complete()
        wait_for(lambda: s.task_mode == linuxcnc.MODE_AUTO, 10, "auto mode")
        drain()
        c.program_open(program); c.wait_complete()
        t0 = time.monotonic()
        c.auto(linuxcnc.AUTO_RUN, 0)
        # wait for the run to start, then for the interpreter to be idle and motion done
        wait_for(lambda: s.interp_state != linuxcnc.INTERP_IDLE, 10, "run start")
        end = t0 + timeout
        while True:
            s.poll()
            drain()
            if (s.interp_state == linuxcnc.INTERP_IDLE and s.queue == 0 and s.inpos
                    and s.exec_state == linuxcnc.EXEC_DONE):
                break
            if time.monotonic() > end:
                c.abort(); c.wait_complete()
                out["status"] = "timeout"
                break
            time.sleep(0.02)
        out["wall_s"] = time.monotonic() - t0
        time.sleep(0.3)  # a few hundred more servo cycles in the sampler, at rest
        drain()
        if out["status"] != "timeout":
            out["status"] = "error" if out["errors"] else "ok"
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - reported in the result file
        out["errors"].append(f"{type(exc).__name__}: {exc}")
        if isinstance(exc, SystemExit):
            out["status"] = "stopped"
            try:
                c.abort(); c.wait_complete()
            except Exception:  # noqa: BLE001
                pass
    finally:
        try:
            c.state(linuxcnc.STATE_OFF); c.wait_complete()
        except Exception:  # noqa: BLE001
            pass
        with open(result_path + ".tmp", "w") as f:
            json.dump(out, f, indent=1)
        os.replace(result_path + ".tmp", result_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
