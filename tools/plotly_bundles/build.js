// Build each bundle of BUNDLES: plotly.js's core with only the trace types it lists, with the
// esbuild settings of plotly.js's own build (its esbuild-config.js), minified.
// Usage: node build.js OUT_DIR
'use strict';
const fs = require('fs');
const path = require('path');
const esbuild = require('esbuild');
const { environmentPlugin } = require('esbuild-plugin-environment');
const { glsl } = require('esbuild-plugin-glsl');
const InlineCSSPlugin = require('esbuild-plugin-inline-css');

// name -> trace types; reports/interactive.py BUNDLES must say the same.
const BUNDLES = {
    '2d': ['scatter', 'box', 'contour'],
    '3d': ['scatter', 'box', 'contour', 'scatter3d'],
};
const version = require('plotly.js/package.json').version;
const out = path.resolve(process.argv[2] || '.');

async function main() {
    for (const [name, traces] of Object.entries(BUNDLES)) {
        const entry = path.join(__dirname, `.entry-${name}.js`);
        fs.writeFileSync(entry, "'use strict';\nvar Plotly = require('plotly.js/lib/core');\n"
            + 'Plotly.register([' + traces.filter((t) => t !== 'scatter')
                .map((t) => `require('plotly.js/lib/${t}')`).join(', ') + ']);\n'
            + 'module.exports = Plotly;\n');
        const file = path.join(out, `plotly-${name}.min.js`);
        await esbuild.build({
            entryPoints: [entry], outfile: file, format: 'iife', globalName: 'Plotly',
            bundle: true, minify: true, sourcemap: false, legalComments: 'eof',
            banner: {js: `/**\n* plotly.js (sinaflex reports, ${traces.join(', ')} - minified)`
                     + ` v${version}\n* Copyright 2012-2026, Plotly, Inc.\n* All rights `
                     + 'reserved.\n* Licensed under the MIT license\n*/'},
            plugins: [InlineCSSPlugin(), glsl({ minify: true }),
                      environmentPlugin({ NODE_DEBUG: false })],
            alias: { regl: '@plotly/regl', stream: 'stream-browserify' },
            define: { global: 'window', 'define.amd': 'false' },
            target: 'es2016', logLevel: 'warning',
        });
        fs.unlinkSync(entry);
        console.log(`${file}: ${fs.statSync(file).size} bytes (${traces.join(', ')})`);
    }
}

main().catch((err) => { console.error(err); process.exit(1); });
