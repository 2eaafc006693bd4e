"""experiments.replay --animate / --video: argument checks and the two writers (see replay's doc)."""

from __future__ import annotations

from experiments._cli import fail

_VIDEO_SUFFIXES = (".gif", ".mp4")


def check_media_args(args) -> None:
    """Every --animate / --video argument checked before any work (one line, exit 2)."""
    for flag, path, ok in (("--animate", args.animate, (".gif",)), ("--video", args.video, _VIDEO_SUFFIXES)):
        if path is None:
            continue
        if path.suffix.lower() not in ok:
            fail(f"{flag} {path}: give a {' or '.join(ok)} path")
        if path.exists() and path.is_dir():
            fail(f"{flag} {path}: is a directory")
    if args.video is not None and args.physics != "mjx":
        fail("--video needs --physics mjx (the video renders the MuJoCo robot)")
    try:
        w, h = (int(v) for v in args.video_size.lower().split("x"))
    except ValueError:
        fail(f"--video-size {args.video_size!r}: expected WxH, e.g. 480x360")
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        fail(f"--video-size {args.video_size!r}: width and height must be 16..4096")
    args.video_wh = (w, h)
    if not args.video_fps > 0:
        fail(f"--video-fps: must be > 0, got {args.video_fps}")
    if args.video is not None:
        from lmnav.io.animate import VideoError, setup_gl

        try:
            setup_gl()  # before MuJoCo is imported: it reads MUJOCO_GL then
        except VideoError as e:
            fail(f"--video: {e}")


def qpos_of(body_state):
    """The MuJoCo qpos of an MJX body state (NIMM: mjx.Data; AMOS II: AmosState.data)."""
    d = getattr(body_state, "data", body_state)
    return d.qpos


def animate_and_video(args, cfg, meta, batch, lane, weights, key, body, physics, roll, tag) -> None:
    """--animate (re-run the lane, GIF of its test trials) and --video (render the greedy trial)."""
    import numpy as np

    if args.animate is not None:
        from lmnav.io.animate import learning_tests, write_learning_gif
        from lmnav.study import trace_saved_lane

        from lmnav.envs.physics import DEFAULT, body_unless_default

        learned = meta.get("physics", DEFAULT)
        print(f"--animate: re-running {tag} ({learned}) with its per-trial weights recorded", flush=True)
        learn_body = body if physics == learned else body_unless_default(batch.static, learned)
        trace = trace_saved_lane(cfg, meta, lane, learn_body)
        info = learning_tests(cfg, trace, lane, key, body=body, max_steps=args.max_steps)
        t_saved = meta["trials"][lane]
        same = info["trials"] == t_saved and np.array_equal(np.asarray(trace[1].agent.w), np.asarray(weights),
                                                            equal_nan=True)
        gif = write_learning_gif(cfg, info, args.animate, title=f"{tag} ({physics})")
        reached = " ".join(f"E{t['E']}:{t['reached']}" for t in info["tests"])
        print(f"wrote {gif}: {len(info['tests'])} test trials (greedy targets reached {reached}); the re-run "
              + ("reproduces the saved weights bitwise" if same else
                 f"differs from the saved run (trials {info['trials']} vs {t_saved}; width schedule "
                 f"{'known' if info['exact'] else 'not saved with these policies'})"), flush=True)
    if args.video is not None:
        from lmnav.envs.physics import mjx_robot
        from lmnav.io.animate import VideoError, render_mujoco, write_frames

        nph = batch.static.n_phases
        seq = list(cfg.arena.sequence)
        qpos = np.asarray(roll["body"])
        dt = float(batch.static.dt)
        every = max(1, int(round(1.0 / (args.video_fps * dt))))
        sd = np.asarray(roll["sd"])
        w, h = args.video_wh
        try:
            frames = render_mujoco(body.xml, qpos, width=w, height=h, every=every,
                                   distance=mjx_robot(batch.static.kind).camera_distance,
                                   overlay=lambda i: (f"{tag}, MJX {batch.static.kind.upper()}: t = {i * dt:.1f} s\n"
                                                      f"reached {int(sd[i])}/{nph} of {', '.join(seq)}"))
            out = write_frames(frames, args.video, fps=args.video_fps)
        except VideoError as e:
            fail(f"--video: {e}")
        from PIL import Image

        k = len(frames) // 3 if args.video_frame is None else min(max(0, args.video_frame), len(frames) - 1)
        png = out.with_suffix(out.suffix + ".png")
        Image.fromarray(frames[k]).save(png)
        print(f"wrote {out}: {len(frames)} frames ({w}x{h}, one per {every * dt:.2f} s of the "
              f"{roll['steps'] * dt:.1f} s greedy trial, reached {roll['reached']}/{nph}); frame {k} as {png}",
              flush=True)
