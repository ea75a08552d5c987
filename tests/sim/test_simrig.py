"""Simulated rig: protocol conformance, fault accounting, firmware behaviour, plants, pty
serving."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from finray_driver import calibration as C
from finray_driver import protocol as P
from finray_driver.errors import DriverError
from finray_driver.serial_link import SerialLink
from finray_model.frem import Chain
from finray_sim import (
    ExperimentProfile,
    FaultConfig,
    FremPlant,
    PhysicalState,
    SimBoard,
    SimConfig,
    SimError,
    SimRig,
)

KT = 0.35


def constant_physics(torque=0.2, force=2.5, angle=0.1):
    return lambda t, duty: PhysicalState(torque, torque / KT, force, angle)


def run_board(board, seconds, dt=0.0007, t0=0.0, commands=()):
    """Tick the board from t0 for ``seconds``; ``commands``: [(t, bytes)]. Returns (bytes,
    t_end)."""
    out = bytearray()
    cmds = sorted(commands)
    t = t0
    while t < t0 + seconds:
        t += dt
        while cmds and cmds[0][0] <= t:
            out += board.receive(cmds.pop(0)[1], t)
        out += board.tick(t)
    return bytes(out), t


def samples(events):
    return [e for e in events if isinstance(e, P.Sample)]


def test_fault_free_output_parses_with_zero_faults():
    cfg = SimConfig(seed=1, clock_skew_ppm=200.0)
    board = SimBoard(cfg, constant_physics())
    board.power_on(0.0)
    data, _ = run_board(board, 3.0)
    parser = P.FrameParser()
    evs = parser.feed(data)
    st = parser.stats
    assert isinstance(evs[0], P.Banner) and evs[0] == P.Banner(
        P.PROTOCOL_VERSION, cfg.firmware, 1000, 250, P.RESET_POWER_ON
    )
    s = samples(evs)
    assert st.bad_lines == 0 and st.garbage_bytes == 0 and st.dropped_frames == 0 and st.resets == 0
    assert len(s) == board.stats.frames_sent == board.stats.frames_generated
    assert [x.seq for x in s] == list(range(len(s)))
    assert len(s) == pytest.approx((3.0 - cfg.boot_delay) * 1000, abs=2)
    dts = np.diff([x.device_time_us for x in s])
    assert np.all(np.abs(dts - 1000 * (1 + 200e-6)) <= 1)  # the skewed device clock
    # sensor models: current from torque / K_t, quantised to the 0.1 mA shunt LSB
    cal = C.Calibration(
        torque_constant=KT,
        load_cell_tare=cfg.load_cell_offset,
        load_cell_scale=cfg.load_cell_scale,
        counts_per_rev=cfg.counts_per_rev,
    )
    m = [cal.convert_sample(x) for x in s]
    assert np.mean([x.motor_torque for x in m]) == pytest.approx(0.2, abs=0.5e-3)
    assert np.std([x.current for x in m]) == pytest.approx(cfg.current_noise, rel=0.1)
    fresh = [x for x, mm in zip(s, m, strict=True) if x.load_cell_fresh]
    assert len(fresh) == pytest.approx(
        (3.0 - cfg.boot_delay) * cfg.hx711_rate, abs=2
    )  # the HX711's own rate
    assert np.mean([cal.convert_sample(x).load_cell_force for x in fresh]) == pytest.approx(
        2.5, abs=0.01
    )
    assert {x.encoder_counts for x in s} == {round(0.1 * cfg.counts_per_rev / (2 * math.pi))}


def test_injected_faults_are_all_counted_exactly():
    faults = FaultConfig(garbage_prob=0.05, drop_prob=0.03, bad_checksum_prob=0.04)
    board = SimBoard(SimConfig(seed=7, faults=faults), constant_physics())
    board.power_on(0.0)
    data, t = run_board(board, 8.0)
    board.config.faults = FaultConfig()  # a clean tail reveals the last gaps
    tail, _ = run_board(board, 0.1, t0=t)
    parser = P.FrameParser()
    first = samples(parser.feed(data + tail))[0].seq  # frames lost before it are no gap
    st, inj = parser.stats, board.stats
    assert (
        inj.dropped_injected > 100 and inj.bad_checksums_injected > 100 and inj.garbage_bursts > 100
    )
    assert st.checksum_errors == inj.bad_checksums_injected
    assert st.garbage_bytes == inj.garbage_bytes_injected
    assert st.dropped_frames == inj.dropped_injected + inj.bad_checksums_injected - first
    assert st.samples == inj.frames_sent - inj.bad_checksums_injected
    assert st.bad_lines == st.checksum_errors


def test_spontaneous_resets_are_counted():
    board = SimBoard(
        SimConfig(seed=3, faults=FaultConfig(reset_rate=1.0), boot_delay=0.05), constant_physics()
    )
    board.power_on(0.0)
    data, _ = run_board(board, 10.0)
    parser = P.FrameParser()
    evs = parser.feed(data)
    assert board.stats.resets_injected >= 3
    assert parser.stats.resets == board.stats.resets_injected
    assert parser.stats.banners == board.stats.resets_injected + 1
    assert parser.stats.bad_lines == 0 and parser.stats.dropped_frames == 0
    assert (
        sum(isinstance(e, P.Banner) and e.reset_cause == P.RESET_WATCHDOG for e in evs)
        == board.stats.resets_injected
    )


def test_commands_acks_watchdog_tare_and_rate():
    cfg = SimConfig(seed=2, load_cell_noise=0.0)
    board = SimBoard(cfg, constant_physics(force=1.0, angle=0.2))
    board.power_on(0.0)
    c = P.encode_command
    cmds = [
        (0.50, c("P", 1)),
        (0.60, c("M", 2, 5000)),
        (0.70, c("M", 3, 20000)),
        (0.80, c("T", 4, 8)),
        (0.81, c("T", 5, 8)),
        (0.90, c("E", 6)),
        (1.00, c("R", 7, 250)),
        (1.20, c("X", 8)),
        (1.30, b"$M,9,1*0000\n"),
        (1.35, c("M", 10, -3000)),
    ]
    data, _ = run_board(board, 2.5, dt=0.0005, commands=cmds)
    parser = P.FrameParser()
    evs = parser.feed(data)
    acks = {e.cmd_id: e for e in evs if isinstance(e, (P.Ack, P.Nak))}
    assert acks[1] == P.Ack(1, "P", P.PROTOCOL_VERSION)
    assert acks[2] == P.Ack(2, "M", 5000)
    assert acks[3] == P.Ack(3, "M", 10000)  # clipped
    assert acks[5] == P.Nak(5, "T", P.NAK_BUSY)
    offset = cfg.load_cell_offset + round(1.0 / cfg.load_cell_scale)
    assert acks[4] == P.Ack(4, "T", offset)  # noise-free: the exact reading
    assert acks[7] == P.Ack(7, "R", 250) and acks[8] == P.Ack(8, "X", 0)
    assert acks[0] == P.Nak(0, "?", P.NAK_CHECKSUM)  # the corrupted M line
    s = samples(evs)

    def at(t):  # the sample closest to device time t (s after boot)
        return min(s, key=lambda x: abs(x.device_time_us * 1e-6 - (t - cfg.boot_delay)))

    assert at(0.65).command_raw == 5000
    assert at(0.75).command_raw == 10000 and at(0.75).flags & P.FLAG_MOTOR_SATURATED
    assert at(0.95).load_raw == 0 and at(0.95).encoder_counts == 0  # tared, zeroed
    assert at(0.85).encoder_counts == round(0.2 * cfg.counts_per_rev / (2 * math.pi))
    late = [x for x in s if x.device_time_us * 1e-6 > 1.05 - cfg.boot_delay]
    assert np.allclose(
        np.diff([x.device_time_us for x in late[:50]]),
        4000 * (1 + cfg.clock_skew_ppm * 1e-6),
        atol=1,
    )
    assert at(1.25).command_raw == 0
    assert at(1.40).command_raw == -3000
    # host silent since 1.35 s: the watchdog stops the motor 250 ms later and says so
    after = at(1.35 + 0.25 + 0.05)
    assert after.command_raw == 0 and after.flags & P.FLAG_WATCHDOG_STOP
    assert board.stats.watchdog_stops == 1


def test_bootloader_swallows_commands_and_banner_after_reset():
    board = SimBoard(SimConfig(seed=0), constant_physics())
    board.power_on(0.0)
    assert board.receive(P.encode_command("P", 1), 0.1) == b""  # still in the bootloader
    data, t = run_board(board, 0.5)
    board.reset(t, P.RESET_EXTERNAL)
    data2, _ = run_board(board, 0.5, t0=t)
    parser = P.FrameParser()
    evs = parser.feed(data + data2)
    banners = [e for e in evs if isinstance(e, P.Banner)]
    assert [b.reset_cause for b in banners] == [P.RESET_POWER_ON, P.RESET_EXTERNAL]
    assert parser.stats.resets == 1 and board.stats.host_resets == 1


def test_plant_agrees_with_small_angle_statics_and_satisfies_joint_equilibrium():
    chain = Chain.paper()
    frem = FremPlant(chain)
    th_f, f_f = frem.solve(0.01)
    # small angles, rigid cell touching link 5 at 5 mm (gap 0): K theta = tau e_1 - J_y^T F with
    # J_y the y row of the point Jacobian (eq. 23) at theta = 0 and the contact held at y = 0
    jy = chain.point_jacobian(np.zeros(chain.n), 5, 0.005)[1]
    loaded = np.arange(chain.n) < 5  # joints beyond the contact carry no load
    kinv = np.where(loaded, 1.0 / np.where(loaded, chain.stiffness, 1.0), 0.0)
    f_lin = jy[0] * kinv[0] * 0.01 / float(np.sum(jy**2 * kinv))
    th_lin = np.zeros(chain.n)
    th_lin[0] = 0.01 * kinv[0]
    th_lin -= kinv * jy * f_lin
    assert f_f > 0 and f_lin == pytest.approx(f_f, rel=0.02)
    assert np.allclose(th_f, th_lin, atol=2e-4)
    for tau in (0.1, 0.3, 0.4944):
        theta, force = frem.solve(tau)
        # joint j: k_j theta_j = tau e_j1 + moment of the cell's force (0, -F) at the contact point
        p = chain.point_on_link(theta, 5, 0.005)
        o = chain.joint_positions(theta)[:5]
        moment = -force * (p[0] - o[:, 0])
        lhs = chain.stiffness[:5] * theta[:5]
        rhs = moment + np.r_[tau, 0, 0, 0, 0]
        assert np.allclose(lhs, rhs, atol=1e-9)
        assert np.allclose(theta[5:], 0.0)  # nothing loads the distal links
        assert abs(p[1]) < 1e-9  # on the cell's face (rigid cell, gap 0)
    forces = [frem.solve(t)[1] for t in np.linspace(0.0, 0.5, 11)]
    assert np.all(np.diff(forces) > 0)
    theta, force = frem.solve(-0.2)  # pulling away: no contact
    assert force == 0.0 and theta[0] == pytest.approx(-0.2 / chain.stiffness[0])


def test_experiment_profile_is_the_papers_test():
    prof = ExperimentProfile.paper()
    assert prof.torque(0.5) == 0.0 and prof.torque(2.0) == pytest.approx(0.4944 / 2)
    assert prof.torque(4.5) == pytest.approx(0.4944) and prof.torque(prof.duration + 1) == 0.0
    assert prof.duty(4.5, 0.6) == pytest.approx(0.4944 / 0.6)
    with pytest.raises(SimError):
        ExperimentProfile((0.0,), (0.0,))


def test_rig_over_a_pty_with_experiment_and_unplug(tmp_path):
    cfg = SimConfig(seed=5, boot_delay=0.05, plant="frem")  # the FREM's own theta_1 read below
    with SimRig(cfg, link=tmp_path / "tty") as rig:
        parser = P.FrameParser()
        with SerialLink(rig.port) as link:
            link.open(timeout=2.0)
            parser.expect_reset()
            t_end = time.monotonic() + 10.0  # a bound, not a rate: counts below
            evs = []
            while time.monotonic() < t_end and len(samples(evs)) < 300:
                evs += parser.feed(link.read())
            assert any(isinstance(e, P.Banner) and e.reset_cause == P.RESET_EXTERNAL for e in evs)
            assert rig.stats.host_resets >= 1
            got = samples(evs)
            assert (
                len(got) >= 300 and parser.stats.bad_lines == 0 and parser.stats.dropped_frames == 0
            )
            # consecutive samples, 1 ms apart in device time (1 kHz, within the clock skew)
            assert [s.seq for s in got] == list(range(got[0].seq, got[0].seq + len(got)))
            span_us = got[-1].device_time_us - got[0].device_time_us
            assert span_us == pytest.approx((len(got) - 1) * 1000, rel=1e-3)
            link.write(P.encode_command("M", 1, 5000))
            t_end = time.monotonic() + 0.2  # < the 250 ms watchdog
            while time.monotonic() < t_end and P.Ack(1, "M", 5000) not in evs:
                evs += parser.feed(link.read())
            assert P.Ack(1, "M", 5000) in evs
            time.sleep(0.02)
            st = rig.state()
            assert st.duty == 0.5 and st.motor_torque == pytest.approx(
                0.3, rel=0.01
            )  # 0.5 x stall torque
            assert st.load_force > 0 and st.theta[0] > 0 and st.plant == "frem"
            rig.unplug()
            with pytest.raises(DriverError, match="disconnected"):
                for _ in range(100):
                    link.read()
            assert not link.is_open
            rig.plug()
            link.open(timeout=2.0)  # same path, new pty
            parser.expect_reset()
            t_end = time.monotonic() + 0.4
            evs = []
            while time.monotonic() < t_end:
                evs += parser.feed(link.read())
            assert len(samples(evs)) > 100 and parser.stats.bad_lines == 0
        rig.start_experiment(ExperimentProfile((0.0, 0.5), (0.3, 0.3)))
        time.sleep(0.1)
        st = rig.state()
        assert st.experiment_active and st.duty == pytest.approx(0.5)  # 0.3 N m / 0.6 N m stall
    assert not (tmp_path / "tty").exists()


@pytest.mark.slow
def test_calibration_round_trip_recovers_the_simulated_constants(tmp_path):
    """Fig. 9 on the simulated rig: weights on the lever and on the cell -> CLI record -> CLI
    fit."""
    kt, bias = 0.3, 0.015
    cfg = SimConfig(seed=11, torque_constant=kt, current_bias=bias, boot_delay=0.05)
    motor_csv, lc_csv = tmp_path / "motor.csv", tmp_path / "lc.csv"
    with SimRig(cfg, link=tmp_path / "tty") as rig:
        for mass in (0.0, 0.1, 0.2, 0.3, 0.4):
            rig.set_fixture("calibration", lever_mass=mass, lever_arm=0.1, cell_mass=mass)
            common = ["--port", rig.port, "--duration", "0.3", "--settle", "0.05"]
            assert (
                C.main(
                    [
                        "record",
                        "motor",
                        *common,
                        "--csv",
                        str(motor_csv),
                        "--mass",
                        str(mass),
                        "--lever-arm",
                        "0.1",
                    ]
                )
                == 0
            )
            assert (
                C.main(["record", "load_cell", *common, "--csv", str(lc_csv), "--mass", str(mass)])
                == 0
            )
    out = tmp_path / "cal.yaml"
    assert C.main(["motor", str(motor_csv), "-o", str(out)]) == 0
    assert C.main(["load-cell", str(lc_csv), "--base", str(out), "-o", str(out)]) == 0
    cal = C.load_calibration(out)
    fit = cal.fits["motor"]
    assert abs(cal.torque_constant - kt) < max(3 * fit["torque_constant_sigma"], 1e-4)
    assert cal.torque_constant == pytest.approx(kt, rel=0.01)
    assert cal.torque_offset == pytest.approx(cfg.torque_offset, abs=1e-3)
    assert cal.load_cell_scale == pytest.approx(cfg.load_cell_scale, rel=0.01)
    assert cal.load_cell_tare == pytest.approx(
        cfg.load_cell_offset, abs=3 * cal.fits["load_cell"]["tare_sigma"] + 5
    )


def test_reconnect_loop_follows_injected_disconnects(tmp_path):
    """FaultConfig.disconnect_*: the rig unplugs and replugs itself; SerialLink.run reconnects each
    time."""
    import threading

    cfg = SimConfig(
        seed=8, boot_delay=0.05, faults=FaultConfig(disconnect_period=0.4, disconnect_duration=0.2)
    )
    events = {"connect": 0, "disconnect": 0, "banners": 0}
    parser = P.FrameParser()

    def on_data(data, t_ns, perf_ns):
        events["banners"] += sum(isinstance(e, P.Banner) for e in parser.feed(data))

    def on_connect():
        events["connect"] += 1
        parser.expect_reset()

    stop = threading.Event()
    with SimRig(cfg, link=tmp_path / "tty") as rig:
        link = SerialLink(rig.port)
        th = threading.Thread(
            target=link.run,
            args=(on_data, stop),
            kwargs={
                "on_connect": on_connect,
                "reconnect_period": 0.05,
                "on_disconnect": lambda r: events.__setitem__(
                    "disconnect", events["disconnect"] + 1
                ),
            },
        )
        th.start()
        deadline = time.monotonic() + 10.0
        while rig.stats.unplugs < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        while events["connect"] <= rig.stats.unplugs and time.monotonic() < deadline:
            time.sleep(0.05)
        stop.set()
        th.join(timeout=5.0)
    assert rig.stats.unplugs >= 3
    assert events["disconnect"] >= 3 and events["connect"] >= rig.stats.unplugs + 1
    assert events["banners"] >= 3 and parser.stats.bad_lines == 0
