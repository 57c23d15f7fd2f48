"""The ``orthoglide-post`` command: wires the library together, holds no logic of its own."""
from __future__ import annotations

import json
import sys

import click

from .errors import OrthoglideError
from .machine import Machine

ASSUMPTION_NOTE = ("Joint velocity and acceleration defaults (1000 mm/s, 10000 mm/s^2) are "
                   "ASSUMPTIONS: no published figure for the prototype's actuators was found. "
                   "Give your drives' limits in a machine file (--machine).")


class _MainGroup(click.Group):
    """``orthoglide-post PART...`` is the main form; ``orthoglide-post machine`` a subcommand.
    Anything that is not a subcommand name goes to the default command ``run``."""

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h", "--version"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


def load_machine(machine_opt: str | None) -> Machine:
    if machine_opt is None:
        return Machine.default()
    if machine_opt in ("prototype", "default", "paper"):
        return Machine.preset(machine_opt)
    return Machine.from_toml(machine_opt)


def _fail(e: OrthoglideError, debug: bool):
    if debug:
        raise e
    click.echo(str(e), err=True)
    sys.exit(2)


@click.group(cls=_MainGroup, context_settings={"help_option_names": ["-h", "--help"]},
             epilog="Main form: orthoglide-post [OPTIONS] PART... (see 'orthoglide-post run --help'). "
                    + ASSUMPTION_NOTE)
@click.version_option(package_name="orthoglide-post")
def main():
    """G-code post-processor and machining verifier for the Orthoglide PKM."""


@main.command("machine", epilog=ASSUMPTION_NOTE)
@click.option("--machine", "machine_opt", metavar="FILE.toml|prototype|paper",
              help="Machine file or built-in preset (default: the prototype).")
@click.option("--design", "design_side", type=float, metavar="SIDE",
              help="Derive a new design for this cube side (mm) instead.")
@click.option("--psi", "psi", default="0.5,2", show_default=True, metavar="LO,HI",
              help="Velocity-factor bounds for --design.")
@click.option("--json", "json_out", is_flag=True, help="Print the figures as JSON.")
@click.option("--debug", is_flag=True, help="Show tracebacks.")
def machine_cmd(machine_opt, design_side, psi, json_out, debug):
    """Show the derived machine: L, the cube, joint ranges, limits and psi over the cube."""
    try:
        if design_side is not None:
            try:
                lo, hi = (float(v) for v in psi.split(","))
            except ValueError:
                raise OrthoglideError(f"--psi must be LO,HI, got {psi!r}") from None
            m = Machine.from_design(design_side, (lo, hi))
        else:
            m = load_machine(machine_opt)
    except OrthoglideError as e:
        _fail(e, debug)
    s = m.summary()
    if json_out:
        click.echo(json.dumps(s, indent=2))
        return
    f3 = lambda v: "[" + ", ".join(f"{x:.3f}" for x in v) + "]"  # noqa: E731
    click.echo(f"{s['name']}  ({s['source']})")
    click.echo(f"  leg length L        {s['leg_length_mm']:.3f} mm")
    click.echo(f"  cube side           {s['cube_side_mm']:.3f} mm, psi bounds "
               f"[{s['psi_bounds'][0]:.4g}, {s['psi_bounds'][1]:.4g}]")
    click.echo(f"  cube (machine frame) min {f3(s['cube_min_mm'])}  max {f3(s['cube_max_mm'])} mm")
    click.echo(f"  cube centre         {f3(s['cube_centre_mm'])} mm (isotropic point at 0)")
    click.echo(f"  joint strokes       min {f3(s['joint_min_mm'])}  max {f3(s['joint_max_mm'])} mm")
    click.echo(f"  joint velocity      {f3(s['joint_velocity_mm_s'])} mm/s"
               + ("  (assumed)" if s["limits_assumed"] else ""))
    click.echo(f"  joint acceleration  {f3(s['joint_acceleration_mm_s2'])} mm/s^2"
               + ("  (assumed)" if s["limits_assumed"] else ""))
    click.echo(f"  psi over the cube   [{s['psi_over_cube'][0]:.4f}, {s['psi_over_cube'][1]:.4f}]")
    click.echo(f"  program origin      {f3(s['origin_mm'])} mm (machine frame)")
