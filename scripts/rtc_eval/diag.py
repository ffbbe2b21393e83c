"""policy_node diagnostics from a stack bag: infer_ms and rtc frozen/prefix steps (medians, p90)."""
import glob, json, sys
import numpy as np
from mcap_ros2.reader import read_ros2_messages

def diag(bag):
    infer, frozen, plen = [], [], []
    for f in sorted(glob.glob(f"{bag}/*.mcap")):
        for m in read_ros2_messages(f, topics=["/diagnostics"]):
            for st in m.ros_msg.status:
                if st.name != "policy_node" and "policy" not in st.name:
                    continue
                v = {kv.key: kv.value for kv in st.values}
                if "infer_ms" in v:
                    infer.append(float(v["infer_ms"]))
                    if "rtc_frozen_steps" in v:
                        frozen.append(int(v["rtc_frozen_steps"])); plen.append(int(v["rtc_prefix_steps"]))
    out = {"chunks": len(infer), "infer_ms_p50": float(np.median(infer)) if infer else None,
           "infer_ms_p90": float(np.percentile(infer, 90)) if infer else None}
    sent = [f for f in frozen if f >= 0]
    out["prefixed"] = len(sent)
    if sent:
        out["frozen_p50"] = float(np.median(sent)); out["frozen_max"] = int(max(sent))
        out["prefix_len_p50"] = float(np.median([p for p in plen if p > 0]))
    return out

if __name__ == "__main__":
    print(json.dumps(diag(sys.argv[1])))
