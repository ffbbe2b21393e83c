"""Chunk-to-chunk agreement from a stack bag: for consecutive /action_chunk messages, the RMS
(mm per step, translation channels) between the new chunk's first F steps and the previous
chunk's steps at the same times (offset from the header stamps), F = 7 (the median frozen
length of the guided runs) and over the whole overlap."""
import glob, json, sys
import numpy as np
from mcap_ros2.reader import read_ros2_messages

def chunks(bag):
    out = []
    for f in sorted(glob.glob(f"{bag}/*.mcap")):
        for m in read_ros2_messages(f, topics=["/action_chunk"]):
            msg = m.ros_msg
            s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            a = np.array([p.positions for p in msg.points])
            out.append((s, a))
    return out

def agreement(bag, dt=1 / 30, F=7):
    cs = chunks(bag)
    first, whole = [], []
    for (s0, a0), (s1, a1) in zip(cs, cs[1:]):
        k = int(round((s1 - s0) / dt))
        if k <= 0 or k >= len(a0) - F:
            continue
        ov = a0[k:]
        first.append(np.sqrt(np.mean((a1[:F, :3] - ov[:F, :3]) ** 2)) * 1e3)
        whole.append(np.sqrt(np.mean((a1[:len(ov), :3] - ov[:, :3]) ** 2)) * 1e3)
    return {"pairs": len(first), "first7_rms_mm_p50": float(np.median(first)),
            "overlap_rms_mm_p50": float(np.median(whole))}

if __name__ == "__main__":
    print(json.dumps(agreement(sys.argv[1])))
