# Print an optspec for argparse to handle cmd's options that are independent of any subcommand.
function __fish_magcal_cli_global_optspecs
    string join \n h/help V/version
end

function __fish_magcal_cli_needs_command
    # Figure out if the current invocation already has a command.
    set -l cmd (commandline -opc)
    set -e cmd[1]
    argparse -s (__fish_magcal_cli_global_optspecs) -- $cmd 2>/dev/null
    or return
    if set -q argv[1]
        # Also print the command, so this can be used to figure out what it is.
        echo $argv[1]
        return 1
    end
    return 0
end

function __fish_magcal_cli_using_subcommand
    set -l cmd (__fish_magcal_cli_needs_command)
    test -z "$cmd"
    and return 1
    contains -- $cmd[1] $argv
end

complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -s h -l help -d 'Print help'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -s V -l version -d 'Print version'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "calibrate" -d 'Fit a calibration to a log of a sensor rotated in a constant field'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "live" -d 'Calibrate while the sensor is turned: readings streamed in (standard input, a serial port, a file being written), coverage and the predicted error shown as they fill in, stopped when the predicted error over the whole sphere is within the tolerance'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "apply" -d 'Apply a calibration to a log: calibrated vectors and |h_c| as CSV or MCAP'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "report" -d 'Draw a self-contained HTML report of a calibration on its log'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "export" -d 'Write a calibration in a firmware-ready form (C header, Rust, JSON, ArduPilot, PX4, MATLAB)'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "simulate" -d 'Simulate a fluxgate turned in the Earth field: a log with its true calibration beside it'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "history" -d 'A fleet\'s history: each device\'s calibrations in time order (from calibrate --table), and each change of offset, gains or axes beyond the two calibrations\' combined uncertainty'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "completions" -d 'Print the shell completions of magcal-cli (e.g. `magcal-cli completions bash > ~/.local/share/bash-completion/completions/magcal-cli`)'
complete -c magcal-cli -n "__fish_magcal_cli_needs_command" -f -a "help" -d 'Print this message or the help of the given subcommand(s)'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l method -d 'Calibration method: the geometric ellipsoid fit or the paper\'s linear network [default: ellipsoid]' -r -f -a "ellipsoid\t''
network\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l fit -d 'Ellipsoid kind: offset (sphere), diagonal (axis-aligned), full, or auto [default: auto]' -r -f -a "auto\t''
offset\t''
diagonal\t''
full\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l matrix -d 'Form of M: symmetric (the sensor\'s frame kept) or upper-triangular cholesky [default: symmetric]' -r -f -a "cholesky\t''
symmetric\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l refine -d 'Refine the algebraic fit to the maximum-likelihood one under radial noise [default: auto]' -r -f -a "auto\t''
always\t''
off\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l field -d 'Reference field B: mean-radius, median, or a value in the log\'s units [default: mean-radius]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l location -d 'B from the World Magnetic Model (WMM2025) at this place, instead of a given field' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l date -d 'The date of the place\'s field, YYYY-MM-DD (default: today, UTC)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l tolerance -d 'Largest predicted error of |h| over the whole sphere that is accepted (90% bound) [default: 2%]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l window -d 'Moving-average window in seconds applied before fitting (the paper: 0.1)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l rate -d 'Sample rate in Hz (default: from the log\'s time column or metadata)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l min-coverage -d 'Coverage (0..1) below which a low-coverage warning is given' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l reference -d 'Calibrate against the field the magnetometer should have read (wmm)' -r -f -a "wmm\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l yaw -d 'The quick form: the vehicle held still at this yaw, degrees from true north' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l targets -d 'Network: what it is trained on (magnitude, paper, reprojected) [default: magnitude]' -r -f -a "magnitude\t''
paper\t''
reprojected\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l epochs -d 'Network: epochs per round (extended to make enough gradient steps) [default: 300]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l dropout -d 'Network: hidden neurons dropped on every dropout epoch (the paper: 2); 0 = none [default: 0]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l optimizer -d 'Network: gradient step rule [default: adam]' -r -f -a "adam\t''
sgd\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l seed -d 'Network: seed of the split, initial weights, batch order and dropout [default: 0]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l batch-size -d 'Network: samples per gradient step [default: 1024]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l learning-rate -d 'Network: initial step size in normalised units (default: the optimiser\'s own)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l validation -d 'Network: fraction of the samples held out for validation and early stopping [default: 0.1]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l patience -d 'Network: epochs without a better validation loss before a round stops; 0 = never [default: 100]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l rounds -d 'Network: re-projection rounds of targets reprojected [default: 20]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l columns -d 'Text logs: the three magnetometer columns, by header name or 0-based number: "mx,my,mz" or "3,4,5"' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l topic -d 'MCAP logs: the topic to read (needed when several carry magnetometer messages)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l json-pointers -d 'MCAP JSON channels: three JSON pointers to x, y, z (default: /magnetic_field/x… or /x…)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l units -d 'The units of a log whose header does not say them (T, mT, uT, nT, G, mG, counts, …): recorded in the calibration and used by apply and export' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l instance -d 'Vehicle logs (PX4 ULog): the one magnetometer instance to read, by its multi_id (default: every one)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -s o -l output -d 'Write the calibration JSON here instead of stdout' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l table -d 'Calibrate every log given (several paths, directories walked for logs, glob patterns) on every core into one table, .csv or .parquet: a row per log and magnetometer with its device, time, place, fit, M (row-major), b, B, predicted error, 1-sigma, coverage, warnings, and for a log that fails its reason. Rows already in the table (the same file content and options) are kept, not redone' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l device-from -d 'A regular expression over each log\'s path: its `device` group (else its whole match) names the device of a log that does not say its own, its `date` group (`YYYY-MM-DD`, optionally `THH:MM:SS`) dates it, e.g. `(?P<device>[^/]+)/(?P<date>\\d{4}-\\d{2}-\\d{2})`' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l jobs -d 'Logs calibrated at once (default: one per core)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l keep-outliers -d 'Keep every sample in the fit: no outlier rejection'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l keep-repeats -d 'Keep in the fit a sample equal to the one before it'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l validate -d 'Cross-validate in time order: 5 contiguous blocks, each judged by the others\' fit'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l force -d 'Calibrate even when the predicted error is above the tolerance or unknown'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -l salvage -d 'A file cut short (a crashed recording): use its complete records (MCAP) or lines (text) and say what was dropped, instead of refusing it'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -s q -l quiet -d 'No summary on stderr'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand calibrate" -s h -l help -d 'Print help (see more with \'--help\')'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l serial -d 'Read a serial port instead (8N1), e.g. /dev/ttyACM0: lines as for SOURCE' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l baud -d 'The serial port\'s speed, bits per second' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l record -d 'Keep the raw readings the calibration was fitted to: RAW.csv (x,y,z, the units in the header) or RAW.mcap (JSON messages on /magnetometer/raw, the units in the channel\'s metadata); `magcal-cli calibrate RAW` with the same options gives the same calibration to the bit. Written also when the source fails or the calibration is refused or discarded' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l method -d 'Calibration method: the geometric ellipsoid fit or the paper\'s linear network [default: ellipsoid]' -r -f -a "ellipsoid\t''
network\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l fit -d 'Ellipsoid kind: offset (sphere), diagonal (axis-aligned), full, or auto [default: auto]' -r -f -a "auto\t''
offset\t''
diagonal\t''
full\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l matrix -d 'Form of M: symmetric (the sensor\'s frame kept) or upper-triangular cholesky [default: symmetric]' -r -f -a "cholesky\t''
symmetric\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l refine -d 'Refine the algebraic fit to the maximum-likelihood one under radial noise [default: auto]' -r -f -a "auto\t''
always\t''
off\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l field -d 'Reference field B: mean-radius, median, or a value in the log\'s units [default: mean-radius]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l location -d 'B from the World Magnetic Model (WMM2025) at this place, instead of a given field' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l date -d 'The date of the place\'s field, YYYY-MM-DD (default: today, UTC)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l tolerance -d 'Largest predicted error of |h| over the whole sphere that is accepted (90% bound) [default: 2%]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l window -d 'Moving-average window in seconds applied before fitting (the paper: 0.1)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l rate -d 'Sample rate in Hz (default: from the log\'s time column or metadata)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l min-coverage -d 'Coverage (0..1) below which a low-coverage warning is given' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l targets -d 'Network: what it is trained on (magnitude, paper, reprojected) [default: magnitude]' -r -f -a "magnitude\t''
paper\t''
reprojected\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l epochs -d 'Network: epochs per round (extended to make enough gradient steps) [default: 300]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l dropout -d 'Network: hidden neurons dropped on every dropout epoch (the paper: 2); 0 = none [default: 0]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l optimizer -d 'Network: gradient step rule [default: adam]' -r -f -a "adam\t''
sgd\t''"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l seed -d 'Network: seed of the split, initial weights, batch order and dropout [default: 0]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l batch-size -d 'Network: samples per gradient step [default: 1024]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l learning-rate -d 'Network: initial step size in normalised units (default: the optimiser\'s own)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l validation -d 'Network: fraction of the samples held out for validation and early stopping [default: 0.1]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l patience -d 'Network: epochs without a better validation loss before a round stops; 0 = never [default: 100]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l rounds -d 'Network: re-projection rounds of targets reprojected [default: 20]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l columns -d 'Text logs: the three magnetometer columns, by header name or 0-based number: "mx,my,mz" or "3,4,5"' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l topic -d 'MCAP logs: the topic to read (needed when several carry magnetometer messages)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l json-pointers -d 'MCAP JSON channels: three JSON pointers to x, y, z (default: /magnetic_field/x… or /x…)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l units -d 'The units of a log whose header does not say them (T, mT, uT, nT, G, mG, counts, …): recorded in the calibration and used by apply and export' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l instance -d 'Vehicle logs (PX4 ULog): the one magnetometer instance to read, by its multi_id (default: every one)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -s o -l output -d 'Write the calibration JSON here instead of stdout' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l keep-outliers -d 'Keep every sample in the fit: no outlier rejection'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l keep-repeats -d 'Keep in the fit a sample equal to the one before it'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l validate -d 'Cross-validate in time order: 5 contiguous blocks, each judged by the others\' fit'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l force -d 'Calibrate even when the predicted error is above the tolerance or unknown'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -l salvage -d 'A file cut short (a crashed recording): use its complete records (MCAP) or lines (text) and say what was dropped, instead of refusing it'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -s q -l quiet -d 'No summary on stderr'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand live" -s h -l help -d 'Print help (see more with \'--help\')'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -l columns -d 'Text logs: the three magnetometer columns, by header name or 0-based number: "mx,my,mz" or "3,4,5"' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -l topic -d 'MCAP logs: the topic to read (needed when several carry magnetometer messages)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -l json-pointers -d 'MCAP JSON channels: three JSON pointers to x, y, z (default: /magnetic_field/x… or /x…)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -l units -d 'The units of a log whose header does not say them (T, mT, uT, nT, G, mG, counts, …): recorded in the calibration and used by apply and export' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -l instance -d 'Vehicle logs (PX4 ULog): the one magnetometer instance to read, by its multi_id (default: every one)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -l rate -d 'Sample rate in Hz, for MCAP time stamps when the log has no times' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -s o -l output -d 'Output: OUT.csv (t, x, y, z, magnitude) or OUT.mcap (calibrated MagneticField on /magcal/magnetic_field in tesla and std_msgs/Float64 |h_c| on /magcal/field_magnitude)' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -l salvage -d 'A file cut short (a crashed recording): use its complete records (MCAP) or lines (text) and say what was dropped, instead of refusing it'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -s q -l quiet -d 'No messages on stderr'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand apply" -s h -l help -d 'Print help'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -l columns -d 'Text logs: the three magnetometer columns, by header name or 0-based number: "mx,my,mz" or "3,4,5"' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -l topic -d 'MCAP logs: the topic to read (needed when several carry magnetometer messages)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -l json-pointers -d 'MCAP JSON channels: three JSON pointers to x, y, z (default: /magnetic_field/x… or /x…)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -l units -d 'The units of a log whose header does not say them (T, mT, uT, nT, G, mG, counts, …): recorded in the calibration and used by apply and export' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -l instance -d 'Vehicle logs (PX4 ULog): the one magnetometer instance to read, by its multi_id (default: every one)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -s o -l output -d 'Output HTML file' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -l salvage -d 'A file cut short (a crashed recording): use its complete records (MCAP) or lines (text) and say what was dropped, instead of refusing it'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -s q -l quiet -d 'No messages on stderr'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand report" -s h -l help -d 'Print help'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand export" -l as -d 'The form to write' -r -f -a "c-header\t'C header: MAGCAL_MATRIX, MAGCAL_OFFSET, MAGCAL_FIELD and an inline apply function'
rust\t'Rust constants and an apply function'
json\t'The calibration JSON, checked, figures and warnings kept'
ardupilot\t'ArduPilot parameters (COMPASS_OFS_*, COMPASS_DIA_*, COMPASS_ODI_*, COMPASS_SCALE), milligauss'
px4\t'PX4 parameters (CAL_MAG0_*OFF, *SCALE, *ODIAG), gauss'
matlab\t'MATLAB: A and b in MATLAB magcal\'s row-vector convention, C = (D - b) * A'"
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand export" -s o -l output -d 'Write here instead of stdout' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand export" -l device-id -d 'ArduPilot and PX4: the compass\'s device id (COMPASS_DEV_ID, CAL_MAG0_ID), so the firmware applies the parameters to that compass only (default: not written)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand export" -l system-id -d 'PX4: the vehicle\'s MAVLink system id in the QGroundControl file (QGroundControl refuses a whole file whose system id is not the vehicle\'s). Default 1' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand export" -l component-id -d 'PX4: the MAVLink component id in the QGroundControl file. Default 1' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand export" -l instance -d 'A file of several calibrations (a vehicle log\'s magnetometers): the one to export, by its instance (default: every one, for --as ardupilot, px4 and json)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand export" -s h -l help -d 'Print help (see more with \'--help\')'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l coverage -d 'Fraction of the sphere\'s area covered uniformly (static orientations, low-discrepancy) [default: 1]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l samples -d 'Number of samples of a coverage run [default: 20000]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l duration -d 'Duration in seconds of a hand-like tumbling run (instead of a coverage run)' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l rotation -d 'Angular speed of the tumbling, revolutions per second [default: 1]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l noise -d 'White noise sigma per axis, nT [default: 0.1]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l rate -d 'ADC sample rate, Hz [default: 250]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l bandwidth -d 'Sensor bandwidth (first-order), Hz; none by default' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l lsb -d 'Quantisation step, nT; none by default' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l field -d 'Field magnitude |B|, nT (inclined 60 degrees down) [default: 44000]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -l seed -d 'Seed of the sensor\'s errors, the trajectory and the noise [default: 1]' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -s o -l output -d 'Output log: FILE.csv (columns t_s,x_nT,y_nT,z_nT) or FILE.mcap (sensor_msgs/msg/MagneticField on /imu/mag, in tesla). The truth goes to FILE\'s stem + .truth.json' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand simulate" -s h -l help -d 'Print help'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand history" -l device -d 'Only this device' -r
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand history" -l report -d 'Also write the fleet report here (.html): per device, the changed ones first, its offset over time with its 1-sigma and its changes in words' -r -F
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand history" -l json -d 'JSON on stdout instead of words: per device its calibrations and its changes'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand history" -s h -l help -d 'Print help'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand completions" -s h -l help -d 'Print help'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "calibrate" -d 'Fit a calibration to a log of a sensor rotated in a constant field'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "live" -d 'Calibrate while the sensor is turned: readings streamed in (standard input, a serial port, a file being written), coverage and the predicted error shown as they fill in, stopped when the predicted error over the whole sphere is within the tolerance'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "apply" -d 'Apply a calibration to a log: calibrated vectors and |h_c| as CSV or MCAP'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "report" -d 'Draw a self-contained HTML report of a calibration on its log'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "export" -d 'Write a calibration in a firmware-ready form (C header, Rust, JSON, ArduPilot, PX4, MATLAB)'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "simulate" -d 'Simulate a fluxgate turned in the Earth field: a log with its true calibration beside it'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "history" -d 'A fleet\'s history: each device\'s calibrations in time order (from calibrate --table), and each change of offset, gains or axes beyond the two calibrations\' combined uncertainty'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "completions" -d 'Print the shell completions of magcal-cli (e.g. `magcal-cli completions bash > ~/.local/share/bash-completion/completions/magcal-cli`)'
complete -c magcal-cli -n "__fish_magcal_cli_using_subcommand help; and not __fish_seen_subcommand_from calibrate live apply report export simulate history completions help" -f -a "help" -d 'Print this message or the help of the given subcommand(s)'
