"""``rdbev inspect``."""

from __future__ import annotations

import click

from rdbev_data.ingest import inspect_logs

from .._common import Command, echo_report, json_option, reports_errors


def _print_human(report: dict) -> None:
    for src in report["sources"]:
        click.echo(f"{src['path']}  [{src['format']}]")
        for s in src["streams"]:
            click.echo(
                f"  {s['name']:<28} {s['type']:<36} {s['count']:>8} msgs  "
                f"{s['rate_hz']:>8.2f} Hz  -> {s['decoder']}"
            )
        for p in src["sms"]:
            bad = {k: v for k, v in p["bad_by_reason"].items() if v}
            frames = (
                f"; cube frames {p['frames_complete']} complete / {p['frames_incomplete']} incomplete"
                if p["holds_cube"]
                else ""
            )
            click.echo(
                f"  SMS udp:{p['udp_port']}: {p['datagrams']} datagrams, "
                f"{p['bad_datagrams']} bad{f' {bad}' if bad else ''}, "
                f"{p['crc_errors']} CRC errors; {p['carries']}{frames}"
            )
        for key in ("skipped", "truncated_at"):
            if key in src:
                click.echo(f"  {key}: {src[key]}")


@click.command("inspect", cls=Command)
@click.argument("raw", nargs=-1, required=True, type=click.Path(exists=True))
@json_option("the report")
@reports_errors
def command(raw: tuple[str, ...], json_path: str | None) -> None:
    """Show what is in raw logs: streams, message types, counts, rates, time span, which
    decoder takes each, and per UDP port SMS statistics.

    Example: rdbev inspect capture.pcapng drive.mcap --json
    """
    report = inspect_logs(raw)
    echo_report(json_path, report, lambda: _print_human(report))
