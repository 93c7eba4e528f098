# The worlds of the field table (eval's --world-* flags), one per row:
# NAME|FLAGS. Sourced by field-table.sh and sure-table.sh.
c="--world-source continuous"
cs="$c --world-position-sd-m 0.5"
# shellcheck disable=SC2034
rows=(
  "paper|"
  "continuous|$c"
  "continuous-sd05|$cs"
  "continuous-sd05-V05|$cs --world-V 1"
  "continuous-sd05-V15|$cs --world-V 3"
  "continuous-sd05-V2|$cs --world-V 4"
  "continuous-sd05-zero03|$cs --world-zero-p 0.3"
  "continuous-sd05-wind15|$cs --world-wind-offset-deg 15"
)
