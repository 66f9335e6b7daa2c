"""Your own controller in Python: a PI loop on the anode potential (keep φ⁻ at 50 mV vs
Li/Li⁺), stepping a fastcharge Cell one second at a time from 10 % to 80 % SOC."""
import fastcharge

cell = fastcharge.Cell(soc=0.10, ambient_c=20.0)   # built-in VTC5A, converged grid
target_v, kp_a_per_v, ki_a_per_vs = 0.050, 200.0, 20.0  # φ⁻ set-point, PI gains
i_max_a, integral, current_a = 15.0, 0.0, 0.0
y = cell.outputs()
while y["soc"] < 0.80:
    error_v = y["anode_potential_v"] - target_v        # > 0: room for more current
    unclamped = kp_a_per_v * error_v + integral + ki_a_per_vs * error_v
    current_a = min(max(unclamped, 0.0), i_max_a)
    if current_a == unclamped:                           # anti-windup: integrate only
        integral += ki_a_per_vs * error_v                # when not saturated
    y = cell.step(current_a=current_a, r_out_k_per_w=4.2, dt_s=1.0)
    if y["voltage_v"] >= 4.2:                            # hand over to CV: stop here
        break
print(f"{cell.time_s:.0f} s to SOC {y['soc']:.3f}; φ⁻ {y['anode_potential_v'] * 1e3:.1f} mV, "
      f"U {y['voltage_v']:.3f} V, T_core {y['core_temperature_k'] - 273.15:.1f} °C")
